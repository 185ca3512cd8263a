"""robbit_bag.reader: typed reading, topic lookup, salvage of truncated files (ROS-free part)."""

import shutil

import numpy as np
import pytest

from robbit_bag.reader import BagError, read_bag, salvage_file


def _writer(path, **kwargs):
    from robbit_bag.writer import McapBagWriter, qos_dict

    writer = McapBagWriter(path, **kwargs)
    writer.add_topic(
        '/robbit/encoder', 'robbit_msgs/msg/EncoderState', [qos_dict(reliability='best_effort')]
    )
    writer.add_metadata('robbit', {'parameters': '{"a": 1}'})
    return writer


def _encoder(i):
    from rclpy.serialization import serialize_message

    from robbit_msgs.msg import EncoderState

    msg = EncoderState(counts=-i, position=0.5 * i, velocity=1.25 * i)
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(i * 1_000_000, 10**9)
    return serialize_message(msg)


def test_fields_times_and_topic_lookup(tmp_path):
    writer = _writer(tmp_path / 'a.mcap')
    for i in range(50):
        writer.write('/robbit/encoder', _encoder(i), log_time=i * 1_000_000 + 5)
    writer.close()
    run = read_bag(tmp_path / 'a.mcap')
    enc = run.topic('encoder')
    assert enc is run.topic('/robbit/encoder') and run.topic('coder') is None
    assert enc.type == 'robbit_msgs/msg/EncoderState'
    assert (enc.field('counts', int) == -np.arange(50)).all()
    assert (enc.field('velocity') == 1.25 * np.arange(50)).all()
    assert (enc.stamp_ns == np.arange(50) * 1_000_000).all()  # header.stamp
    assert (enc.log_time_ns == enc.stamp_ns + 5).all()
    assert run.parameters == {'a': 1}
    assert run.salvage is None


def test_missing_empty_and_foreign_files_have_clear_errors(tmp_path):
    with pytest.raises(BagError, match='no such bag'):
        read_bag(tmp_path / 'nope.mcap')
    (tmp_path / 'empty.mcap').write_bytes(b'')
    with pytest.raises(BagError, match='never flushed'):
        read_bag(tmp_path / 'empty.mcap')
    (tmp_path / 'text.mcap').write_text('hello')
    with pytest.raises(BagError, match='not an MCAP'):
        read_bag(tmp_path / 'text.mcap')


@pytest.mark.parametrize('compression', ['zstd', 'lz4', 'none'])
def test_salvage_recovers_everything_flushed(tmp_path, compression):
    path = tmp_path / 'live.mcap'
    writer = _writer(path, compression=compression)
    for i in range(300):
        writer.write('/robbit/encoder', _encoder(i), log_time=i)
    writer.flush()  # what the recorder's timer does
    for i in range(300, 340):
        writer.write('/robbit/encoder', _encoder(i), log_time=i)  # still in memory
    killed = tmp_path / 'killed.mcap'
    shutil.copy(path, killed)  # the file as a SIGKILL would leave it
    with pytest.raises(BagError, match='--salvage'):
        read_bag(killed)
    run = read_bag(killed, salvage=True)
    assert run.count('encoder') == 300
    assert run.salvage['truncated'] and run.parameters == {'a': 1}
    report = salvage_file(killed, tmp_path / 'fixed.mcap')
    assert report['messages'] == 300
    fixed = read_bag(tmp_path / 'fixed.mcap')
    assert (fixed.topic('encoder').field('counts', int) == -np.arange(300)).all()
    from rosbags.highlevel import AnyReader

    with AnyReader([tmp_path / 'fixed.mcap']) as reader:
        assert sum(1 for _ in reader.messages()) == 300


def test_salvage_of_a_file_cut_anywhere_is_a_prefix(tmp_path):
    path = tmp_path / 'full.mcap'
    writer = _writer(path, chunk_size=2000)
    for i in range(400):
        writer.write('/robbit/encoder', _encoder(i), log_time=i)
        if i % 97 == 0:
            writer.flush()
    writer.close()
    data = path.read_bytes()
    previous = -1
    for cut in range(8, len(data), max(1, len(data) // 40)):
        part = tmp_path / 'part.mcap'
        part.write_bytes(data[:cut])
        run = read_bag(part, salvage=True)
        n = run.count('encoder')
        assert n >= previous  # more bytes never give fewer messages
        previous = n
        if n:
            assert (run.topic('encoder').field('counts', int) == -np.arange(n)).all()
        assert run.salvage['bytes_lost'] <= cut
    assert read_bag(path, salvage=True).salvage == {
        'truncated': False,
        'bytes_lost': 0,
        'messages': 400,
    }


@pytest.mark.parametrize('type_name', ['RobotState', 'BrakeEvent', 'HwMotorFeedback'])
def test_fixed_layout_fast_path_equals_the_decoder(tmp_path, type_name):
    """Fields read with numpy at computed CDR offsets equal mcap_ros2's decoded values."""
    from rclpy.serialization import serialize_message

    from robbit_bag.writer import McapBagWriter
    from robbit_common.testing import filled_message
    import robbit_msgs.msg

    cls = getattr(robbit_msgs.msg, type_name)
    writer = McapBagWriter(tmp_path / 'f.mcap')
    writer.add_topic('/t', f'robbit_msgs/msg/{type_name}')
    for i in range(30):
        writer.write('/t', serialize_message(filled_message(cls, seed=i)), log_time=i)
    writer.close()
    topic = read_bag(tmp_path / 'f.mcap').topic('/t')
    layout, _ = topic._fast()
    assert 'header.stamp.sec' in layout
    for path, (_, dtype) in layout.items():
        names = path.split('.')
        want = []
        for msg in topic.messages:
            for name in names:
                msg = getattr(msg, name)
            want.append(msg)
        assert (topic.field(path, dtype) == np.array(want, dtype=dtype)).all(), path
    assert (topic.stamp_ns == [(1000 + i) * 10**9 + 123456789 + i for i in range(30)]).all()


def test_two_strings_fall_back_to_the_decoder(tmp_path):
    from rclpy.serialization import serialize_message

    from robbit_bag.writer import McapBagWriter
    from robbit_msgs.msg import MotorState

    writer = McapBagWriter(tmp_path / 'm.mcap')
    writer.add_topic('/m', 'robbit_msgs/msg/MotorState')
    for i, fault in enumerate(['', 'overcurrent', 'x']):
        writer.write('/m', serialize_message(MotorState(current=0.5 * i, fault=fault)), i)
    writer.close()
    topic = read_bag(tmp_path / 'm.mcap').topic('/m')
    assert topic._fast() is None
    assert list(topic.field('current')) == [0.0, 0.5, 1.0]
    assert [m.fault for m in topic.messages] == ['', 'overcurrent', 'x']
