"""Round trip of a real stack run: every message the nodes published is in the bag, and the bag
reads back with every field intact in two independent readers (rosbags, mcap_ros2)."""

import math
import re

import pytest
from test_stack import run_stack

from robbit_common.topics import RECORDED_TOPICS

pytestmark = pytest.mark.ros

PUBLISHED = re.compile(r'\]: published: (.*)$', re.MULTILINE)
RECORDED = {t if t.startswith('/') else f'/robbit/{t}' for t in RECORDED_TOPICS}


def published_counts(log_dir):
    """Per-topic counts each node logged when it went (robbit_common.published)."""
    counts = {}
    for log in log_dir.glob('*.log'):
        for line in PUBLISHED.findall(log.read_text(errors='replace')):
            for item in line.split(', '):
                topic, count = item.rsplit(' ', 1)
                counts[topic] = counts.get(topic, 0) + int(count)
    return counts


def reported_counts(summary):
    """Per-topic counts the nodes reported on /diagnostics (the run summary's `published`)."""
    counts = {}
    for node_counts in summary['published'].values():
        for topic, count in node_counts.items():
            counts[topic] = counts.get(topic, 0) + count
    return counts


def _fields(msg, prefix=''):
    """Flatten a decoded message (rosbags dataclass or mcap_ros2 object) to {path: value}."""
    slots = getattr(msg, '__slots__', None) or list(getattr(msg, '__dataclass_fields__', {}))
    if not slots:
        return {prefix: msg}
    out = {}
    for name in slots:
        if name.startswith('_'):
            continue
        out.update(_fields(getattr(msg, name), f'{prefix}.{name}' if prefix else name))
    return out


def _same(a, b):
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


def test_every_published_message_is_in_the_bag_and_reads_back_intact(tmp_path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.highlevel import AnyReader

    out, summary, _ = run_stack(tmp_path, '--duration', '3', '--pacing', 'lockstep')
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    bag = tmp_path / 'run.mcap'
    logged = published_counts(tmp_path / 'run.logs')
    sent = {topic: n for topic, n in logged.items() if topic in RECORDED}  # not /diagnostics...
    # the nodes' final /diagnostics reports (the summary's figures) say what their logs say
    reported = reported_counts(summary)
    assert {topic: n for topic, n in reported.items() if topic in RECORDED} == sent
    assert {'/clock', '/robbit/sim/state', '/robbit/encoder', '/robbit/mocap/pose'} <= set(sent)

    with AnyReader([bag]) as reader:  # no typestore registration: types from the bag
        by_rosbags = {}
        recorded = {}
        for connection, _, raw in reader.messages():
            recorded[connection.topic] = recorded.get(connection.topic, 0) + 1
            by_rosbags.setdefault(connection.topic, []).append(
                reader.deserialize(raw, connection.msgtype)
            )
    print('per-topic messages in the bag:', dict(sorted(recorded.items())))
    assert recorded == sent, f'bag {recorded} != published {sent}'

    with open(bag, 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        index = {}
        for _, channel, _, decoded in reader.iter_decoded_messages():
            theirs = by_rosbags[channel.topic][index.get(channel.topic, 0)]
            index[channel.topic] = index.get(channel.topic, 0) + 1
            mine, other = _fields(decoded), _fields(theirs)
            assert mine.keys() == other.keys(), channel.topic
            for key in mine:
                assert _same(mine[key], other[key]), f'{channel.topic}.{key}'
    assert index == recorded
    assert summary['hops'] == len(by_rosbags.get('/robbit/brake/events', []))
