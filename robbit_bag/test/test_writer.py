"""robbit_bag.writer without ROS processes: schema text, type hashes, QoS YAML, rosbag2 metadata.

The independent references are rosbags (its MSG parser and RIHS01 hash of the embedded text,
its rosbag2 directory reader with metadata.yaml) and mcap_ros2's decoder.
"""

import pathlib

import pytest
import yaml

from robbit_bag.writer import (
    SEPARATOR,
    McapBagWriter,
    adapt_qos_to_offers,
    bag_metadata,
    leading_stamp_ns,
    message_definition,
    msg_dependencies,
    parse_qos_profiles,
    qos_dict,
    qos_profiles_yaml,
    type_hash,
)
from robbit_common.testing import ROBBIT_MESSAGE_TYPES

ROBBIT_TYPES = list(ROBBIT_MESSAGE_TYPES)  # every robbit_msgs type (robbit_common.testing)


def test_pose_stamped_schema_is_rosbag2s_layout():
    text = message_definition('geometry_msgs/msg/PoseStamped')
    parts = text.split(f'\n{SEPARATOR}\n')
    names = [p.split('\n', 1)[0] for p in parts[1:]]
    assert names == [
        'MSG: geometry_msgs/Pose',
        'MSG: geometry_msgs/Point',
        'MSG: geometry_msgs/Quaternion',
        'MSG: std_msgs/Header',
        'MSG: builtin_interfaces/Time',
    ]
    assert len(text.encode()) == 1690  # the size rosbag2's algorithm gives (docs/hardware.md)
    from ament_index_python.packages import get_package_share_directory

    root = pathlib.Path(get_package_share_directory('geometry_msgs'), 'msg', 'PoseStamped.msg')
    assert text.startswith(root.read_text())  # verbatim, comments included, no delimiter


def test_dependency_parsing_follows_rosbag2s_regex():
    text = (
        '# comment Pose p\nHeader header\nfloat64[3] xyz\nstring<=5 short\nPoint[] points\n'
        'uint8 CONSTANT=1\nbuiltin_interfaces/Time stamp\n'
    )
    assert msg_dependencies(text, 'geometry_msgs') == [
        'builtin_interfaces/Time',
        'geometry_msgs/Header',  # rosbag2 resolves unqualified names in the package, like this
        'geometry_msgs/Point',
    ]


@pytest.mark.parametrize('name', ROBBIT_TYPES)
def test_robbit_schemas_parse_and_hash_like_rosbags(name):
    from rosbags.typesys import get_types_from_msg
    from rosbags.typesys.store import Typestore

    type_name = f'robbit_msgs/msg/{name}'
    text = message_definition(type_name)
    assert f'\n{SEPARATOR}\nMSG: std_msgs/Header\n' in text
    store = Typestore()
    store.register(get_types_from_msg(text, type_name))
    assert store.hash_rihs01(type_name) == type_hash(type_name)


def test_qos_yaml_is_rosbag2_v9():
    text = qos_profiles_yaml([qos_dict(reliability='best_effort', durability='volatile')])
    profiles = yaml.safe_load(text)
    assert list(profiles[0]) == [
        'history',
        'depth',
        'reliability',
        'durability',
        'deadline',
        'lifespan',
        'liveliness',
        'liveliness_lease_duration',
        'avoid_ros_namespace_conventions',
    ]
    assert profiles[0]['history'] == 'unknown' and profiles[0]['depth'] == 0
    assert profiles[0]['deadline'] == {'sec': 9223372036, 'nsec': 854775807}
    assert parse_qos_profiles(text) == profiles
    assert parse_qos_profiles('- reliability: 2\n  durability: 1\n')[0] == {
        'reliability': 'best_effort',
        'durability': 'transient_local',
    }  # v8 integers


def test_subscription_qos_rule():
    rel = qos_dict(reliability='reliable', durability='transient_local')
    be = qos_dict(reliability='best_effort')
    assert adapt_qos_to_offers([rel, rel]) == {
        'reliability': 'reliable',
        'durability': 'transient_local',
    }
    assert adapt_qos_to_offers([rel, be]) == {
        'reliability': 'best_effort',
        'durability': 'volatile',
    }
    assert adapt_qos_to_offers([]) == {'reliability': 'best_effort', 'durability': 'volatile'}


def test_leading_stamp_of_serialized_messages():
    from rclpy.serialization import serialize_message

    from robbit_msgs.msg import BrakeEvent

    msg = BrakeEvent()
    msg.header.stamp.sec, msg.header.stamp.nanosec = 12, 345
    assert leading_stamp_ns(serialize_message(msg)) == 12_000_000_345
    assert leading_stamp_ns(b'\0\1') is None


def test_bag_directory_with_metadata_yaml_reads_in_rosbags_with_hash_check(tmp_path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rclpy.serialization import serialize_message
    from rosbags.highlevel import AnyReader

    from robbit_msgs.msg import RobotState

    bag_dir = tmp_path / 'bag'
    writer = McapBagWriter(bag_dir / 'bag_0.mcap', compression='none')
    writer.add_topic(
        '/robbit/sim/state', 'robbit_msgs/msg/RobotState', [qos_dict(reliability='best_effort')]
    )
    for i in range(5):
        msg = RobotState(x=0.1 * i, in_contact=bool(i % 2))
        msg.header.stamp.sec = i
        writer.write('/robbit/sim/state', serialize_message(msg), i * 10**9 + 7, i * 10**9)
    writer.close()
    meta = bag_metadata(
        relative_path='bag_0.mcap',
        topics=writer.topics.values(),
        start_ns=writer.start_ns,
        end_ns=writer.end_ns,
    )
    (bag_dir / 'metadata.yaml').write_text(
        yaml.safe_dump({'rosbag2_bagfile_information': meta}, sort_keys=False)
    )
    with AnyReader([bag_dir]) as reader:  # checks the RIHS01 digest against the schema
        (conn,) = reader.connections
        assert conn.digest == type_hash('robbit_msgs/msg/RobotState')
        got = [(t, reader.deserialize(raw, conn.msgtype).x) for conn, t, raw in reader.messages()]
    assert got == [(i * 10**9 + 7, 0.1 * i) for i in range(5)]
    with open(bag_dir / 'bag_0.mcap', 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        record = {m.name: m.metadata for m in reader.iter_metadata()}['rosbag2']
        stored = yaml.safe_load(record['serialized_metadata'])
        assert stored['message_count'] == 5 and stored['version'] == 9
        assert stored['topics_with_message_count'][0]['topic_metadata']['offered_qos_profiles']
        times = [(m.log_time, m.publish_time) for _, _, m, _ in reader.iter_decoded_messages()]
    assert times == [(i * 10**9 + 7, i * 10**9) for i in range(5)]


def test_writer_refuses_to_overwrite_and_bad_compression(tmp_path):
    (tmp_path / 'x.mcap').write_bytes(b'old')
    with pytest.raises(FileExistsError):
        McapBagWriter(tmp_path / 'x.mcap')
    with pytest.raises(ValueError, match='compression'):
        McapBagWriter(tmp_path / 'y.mcap', compression='gzip')
