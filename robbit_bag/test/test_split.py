"""Split bag directories, the snapshot cache and the robbit-bag verbs, without ROS processes.

Every bag written here is read back by rosbags (AnyReader on the directory: metadata.yaml, the
RIHS01 check of every topic) and by the mcap reader, independently of robbit_bag's reader.
"""

import json
import pathlib
import subprocess
import sys

from mcap.reader import make_reader
import pytest
import yaml

from robbit_bag import bag
from robbit_bag.info import bag_info, format_info
from robbit_bag.layout import bag_files, read_metadata
from robbit_bag.rewrite import recover, reindex, rewrite, topic_selector
from robbit_bag.split_writer import SnapshotCache, SplitBagWriter
from robbit_bag.writer import McapBagWriter, qos_dict

TOPICS = {
    '/robbit/sim/state': 'robbit_msgs/msg/RobotState',
    '/robbit/encoder': 'robbit_msgs/msg/EncoderState',
}


def _message(type_name: str, index: int) -> bytes:
    from rclpy.serialization import serialize_message

    from robbit_msgs.msg import EncoderState, RobotState

    msg = RobotState(x=0.001 * index) if type_name.endswith('RobotState') else EncoderState()
    if isinstance(msg, EncoderState):
        msg.counts = index
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(index * 1_000_000, 10**9)
    return serialize_message(msg)


def _fill(writer, count: int, split_at=()):
    for name, type_name in TOPICS.items():
        writer.add_topic(name, type_name, [qos_dict(reliability='best_effort')])
    for i in range(count):
        if i in split_at:
            writer.split()
        for name, type_name in TOPICS.items():
            writer.write(name, _message(type_name, i), i * 1_000_000, i * 1_000_000, i + 1)


def _rosbags(path) -> dict[str, list[int]]:
    """{topic: [log time, ...]} as rosbags reads the bag (directory or file)."""
    from rosbags.highlevel import AnyReader

    out: dict[str, list[int]] = {}
    with AnyReader([pathlib.Path(path)]) as reader:
        for connection, t, _raw in reader.messages():
            out.setdefault(connection.topic, []).append(t)
    return out


def _sequences(path) -> dict[str, list[int]]:
    """{topic: [sequence, ...]} over every file of a bag, in file order (mcap's reader)."""
    out: dict[str, list[int]] = {}
    for f in bag_files(path):
        with open(f, 'rb') as handle:
            for _s, channel, message in make_reader(handle).iter_messages():
                out.setdefault(channel.topic, []).append(message.sequence)
    return out


def test_split_by_duration_is_one_bag_for_rosbags_without_loss_or_doubles(tmp_path):
    writer = SplitBagWriter(tmp_path / 'run', max_bag_duration=1.0, compression='lz4')
    writer.add_metadata('robbit', {'parameters': '{}'}, every_file=True)
    _fill(writer, 5500)
    writer.close(custom_data={'lost_total': '0'})
    files = bag_files(tmp_path / 'run')
    assert [f.name for f in files] == [f'run_{i}.mcap' for i in range(6)]
    meta = read_metadata(tmp_path / 'run')
    assert meta['relative_file_paths'] == [f.name for f in files]
    assert [f['message_count'] for f in meta['files']] == [2000] * 5 + [1000]
    # each file holds exactly its second: [k s, k+1 s)
    for k, entry in enumerate(meta['files']):
        assert entry['starting_time']['nanoseconds_since_epoch'] == k * 10**9
    read = _rosbags(tmp_path / 'run')
    for name in TOPICS:
        assert read[name] == [i * 1_000_000 for i in range(5500)]
        assert _sequences(tmp_path / 'run')[name] == list(range(1, 5501))
    info = bag_info(tmp_path / 'run')
    assert {n: t['count'] for n, t in info['topics'].items()} == {
        n: len(v) for n, v in read.items()
    }
    assert info['compression'] == ['lz4'] and info['metadata_yaml'] == 'matches the files'
    # every file stands alone: the robbit record and both topics in each
    for f in files:
        with open(f, 'rb') as handle:
            reader = make_reader(handle)
            assert 'robbit' in {m.name for m in reader.iter_metadata()}
            assert {c.topic for c in reader.get_summary().channels.values()} == set(TOPICS)
    # the project's own reader takes the directory as one run
    run = bag.read_bag(tmp_path / 'run')
    assert run.count('sim/state') == 5500 and run.parameters == {}
    assert run.topic('sim/state').field('x')[-1] == pytest.approx(5.499)
    columns = bag.read_columns(tmp_path / 'run', {'encoder': ('counts',)})
    assert list(columns.topic('encoder').field('counts', int)) == list(range(5500))


def test_split_on_request_and_by_size(tmp_path):
    writer = SplitBagWriter(tmp_path / 'asked')
    _fill(writer, 300, split_at=(100, 250))
    writer.close()
    assert [e['message_count'] for e in read_metadata(tmp_path / 'asked')['files']] == [
        200,
        300,
        100,
    ]
    assert _rosbags(tmp_path / 'asked')['/robbit/encoder'] == [i * 10**6 for i in range(300)]
    sized = SplitBagWriter(tmp_path / 'sized', max_bag_size=20_000, compression='none')
    for name, type_name in TOPICS.items():
        sized.add_topic(name, type_name)
    for i in range(3000):
        for name, type_name in TOPICS.items():
            sized.write(name, _message(type_name, i), i * 10**6)
        if i % 100 == 99:
            sized.flush()  # the recorder flushes on a timer; a file splits after it
    sized.close()
    sizes = [f.stat().st_size for f in bag_files(tmp_path / 'sized')]
    assert len(sizes) > 5 and all(s < 60_000 for s in sizes)
    assert sum(len(v) for v in _rosbags(tmp_path / 'sized').values()) == 6000


def test_snapshot_cache_keeps_the_window_and_the_byte_limit():
    cache = SnapshotCache(max_bytes=0, max_duration=2.0)
    for i in range(10_000):  # 10 s at 1 kHz, two topics interleaved
        cache.add('/a', b'x' * 10, i * 10**6 + 3, i * 10**6, i)  # logged a little later
        cache.add('/b', b'y' * 10, i * 10**6 + 5, i * 10**6, i)
    taken = cache.take(now_ns=9_999 * 10**6)
    times = sorted({e[3] for e in taken})  # the window is on the stamps
    assert times[0] == 7_999 * 10**6 and times[-1] == 9_999 * 10**6
    assert {e[0] for e in taken} == {'/a', '/b'} and len(cache) == 0
    small = SnapshotCache(max_bytes=1000)
    for i in range(500):
        small.add('/a', b'z' * 10, i, 0, i)
    assert len(small) == 100 and small.take()[0][4] == 400
    with pytest.raises(ValueError, match='max_cache'):
        SnapshotCache(0, 0)


def test_filter_convert_reindex_and_recover(tmp_path):
    source = McapBagWriter(tmp_path / 'one.mcap')
    _fill(source, 3000)
    source.close()
    # filter: a topic and a window of 1 s from 0.5 s
    out = rewrite(
        [tmp_path / 'one.mcap'],
        tmp_path / 'part.mcap',
        keep=topic_selector(['encoder']),
        start_offset=0.5,
        duration=1.0,
    )
    assert out['messages'] == 1001
    assert _rosbags(tmp_path / 'part.mcap') == {
        '/robbit/encoder': [i * 10**6 for i in range(500, 1501)]
    }
    # convert: split into a directory, then merge it and the file back, recompressed
    rewrite([tmp_path / 'one.mcap'], tmp_path / 'split', max_bag_duration=1.0)
    assert len(bag_files(tmp_path / 'split')) == 3
    merged = rewrite([tmp_path / 'split', tmp_path / 'part.mcap'], tmp_path / 'm.mcap')
    assert merged['topics'] == {'/robbit/sim/state': 3000, '/robbit/encoder': 4001}
    # reindex: a deleted metadata.yaml comes back the same
    before = read_metadata(tmp_path / 'split')
    (tmp_path / 'split' / 'metadata.yaml').unlink()
    assert reindex(tmp_path / 'split')['files'] == before['files']
    assert len(_rosbags(tmp_path / 'split')['/robbit/encoder']) == 3000
    # recover: the last file cut as a killed recorder leaves it
    last = bag_files(tmp_path / 'split')[-1]
    data = last.read_bytes()
    last.write_bytes(data[: len(data) // 2])
    assert bag_info(tmp_path / 'split')['truncated'] == [last.name]
    done = dict(recover(tmp_path / 'split'))
    assert 'original kept' in done[last]
    read = _rosbags(tmp_path / 'split')
    assert read['/robbit/encoder'][:2000] == [i * 10**6 for i in range(2000)]


def test_cli_info_json_and_errors(tmp_path):
    writer = SplitBagWriter(tmp_path / 'run', max_bag_duration=0.5)
    _fill(writer, 1000)
    writer.close(custom_data={})
    writer_one = McapBagWriter(tmp_path / 'x.mcap')
    writer_one.add_metadata(
        'robbit_recorder',
        {'lost_messages': json.dumps({'/robbit/encoder': 3}), 'lost_total': '3'},
    )
    _fill(writer_one, 10)
    writer_one.close()
    exe = [sys.executable, '-m', 'robbit_bag.cli']
    text = subprocess.run([*exe, 'info', str(tmp_path / 'run')], capture_output=True, text=True)
    assert text.returncode == 0, text.stderr
    assert 'Topic: /robbit/encoder | Type: robbit_msgs/msg/EncoderState | Count: 1000' in (
        text.stdout
    )
    assert 'run_1.mcap' in text.stdout and 'Duration:          0.999000000s' in text.stdout
    data = json.loads(
        subprocess.run(
            [*exe, 'info', '--json', str(tmp_path / 'x.mcap')], capture_output=True, text=True
        ).stdout
    )
    assert data['messages'] == 20 and data['recorder']['lost_messages'] == {'/robbit/encoder': 3}
    assert 'Recorder losses:   3 messages' in format_info(bag_info(tmp_path / 'x.mcap'))
    missing = subprocess.run(
        [*exe, 'info', str(tmp_path / 'nope')], capture_output=True, text=True
    )
    assert missing.returncode == 1 and missing.stderr.strip().endswith('no such bag')
    assert 'Traceback' not in missing.stderr
    helped = subprocess.run([*exe, 'filter', '--help'], capture_output=True, text=True)
    assert helped.returncode == 0 and '--start-offset' in helped.stdout
    assert not (tmp_path / 'run' / 'x').exists()
    with open(tmp_path / 'run' / 'metadata.yaml') as f:
        assert yaml.safe_load(f)['rosbag2_bagfile_information']['version'] == 9
