"""The recorder's rosbag2 features over DDS: ~/split_bagfile, ~/pause and ~/resume, snapshot mode,
topic selection by regex. Real processes (test_recorder.py's publisher, the recorder), services
called from the test's node, bags read back by rosbags and the mcap reader.

The publisher sends one message per topic per step, each stamped with the step's sim time
(1 ms per step) after the step's /clock, so a message's publisher sequence number and its
stamp both count steps: a gap in either is a message that is not in the bag.
"""

import itertools
import json
import pathlib

from mcap.reader import make_reader
import pytest
from std_srvs.srv import Trigger
from test_recorder import (
    ALL_RECORDED,
    BEST_EFFORT,
    CLOCK_START_NS,
    STEP_NS,
    release_publisher,
    start_publisher,
    start_recorder,
    stop,
    wait_for_line,
)

from robbit_bag.info import bag_info
from robbit_bag.layout import bag_files, read_metadata

RELIABLE = [t for t in ALL_RECORDED if t.rsplit('/robbit/', 1)[-1] not in BEST_EFFORT]


def _file_messages(path) -> list[dict[str, list]]:
    """Per file of the bag: {topic: [(publish_time, sequence), ...]} (mcap reader). The
    publish time is the message's header stamp (the step it was sent at): the log time of a
    message that arrived after a later /clock is that clock's."""
    out = []
    for f in bag_files(path):
        topics: dict[str, list] = {}
        with open(f, 'rb') as handle:
            for _s, channel, message in make_reader(handle).iter_messages():
                topics.setdefault(channel.topic, []).append(
                    (message.publish_time, message.sequence)
                )
        out.append(topics)
    return out


def _rosbags_counts(path) -> dict[str, int]:
    from rosbags.highlevel import AnyReader

    counts: dict[str, int] = {}
    with AnyReader([pathlib.Path(path)]) as reader:  # the directory as one bag
        for connection, _t, _raw in reader.messages():
            counts[connection.topic] = counts.get(connection.topic, 0) + 1
    return counts


def _sent_at(log) -> int:
    """The publisher's newest 'STEP <steps>' count (its --progress lines)."""
    lines = [ln for ln in pathlib.Path(log).read_text().splitlines() if ln.startswith('STEP ')]
    return int(lines[-1].split()[1]) if lines else 0


@pytest.mark.ros
def test_split_on_the_service_loses_nothing_and_doubles_nothing(
    ros_processes, test_node, tmp_path
):
    from diagnostic_msgs.msg import DiagnosticArray

    reports = []  # the recorder's /diagnostics stamps: its node clock, sim time
    test_node.node.create_subscription(
        DiagnosticArray,
        '/diagnostics',
        lambda m: reports.extend(
            m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
            for s in m.status
            if s.name == '/robbit/recorder'
        ),
        10,
    )
    bag = tmp_path / 'asked'  # no .mcap suffix: a bag directory
    recorder = start_recorder(ros_processes, bag)
    publisher, log = start_publisher(tmp_path, '--count', '600', '--period', '0.004', '--progress')
    try:
        release_publisher(publisher, log, recorder, ALL_RECORDED)
        for at in (150, 350):
            test_node.spin_until(lambda at=at: _sent_at(log) >= at, 60, f'step {at}')
            response = test_node.call(Trigger, '/robbit/recorder/split_bagfile')
            assert response.success, response.message
        sent = json.loads(wait_for_line(log, 'SENT', proc=publisher))
        assert recorder.stop() == 0, recorder.output()
    finally:
        stop(publisher)
    files = _file_messages(bag)
    assert len(files) == 3 and all(files), [list(f) for f in files]
    for topic in RELIABLE:
        sequences = [s for f in files for _t, s in f.get(topic, [])]
        assert sequences == list(range(1, len(sequences) + 1)), topic  # no gap, no double
        name = topic if topic == '/clock' else topic.rsplit('/robbit/', 1)[-1]
        assert len(sequences) == sent[name], topic
    # rosbags opens the directory as one bag; robbit-bag info counts the same
    counts = _rosbags_counts(bag)
    info = bag_info(bag)
    assert {t: v['count'] for t, v in info['topics'].items()} == counts
    assert info['metadata_yaml'] == 'matches the files'
    assert info['recorder']['splits'] == 2 and info['recorder']['lost_total'] == 0
    # the recorder sets its node clock from the /clock it takes (no rclpy /clock dispatch):
    # its reports during the run are stamped in the publisher's sim time
    assert any(CLOCK_START_NS <= t <= CLOCK_START_NS + 600 * STEP_NS for t in reports), reports


@pytest.mark.ros
def test_pause_leaves_a_gap_of_the_pause_and_loses_nothing_else(
    ros_processes, test_node, tmp_path
):
    bag = tmp_path / 'paused.mcap'
    recorder = start_recorder(ros_processes, bag)
    publisher, log = start_publisher(tmp_path, '--count', '900', '--period', '0.004', '--progress')
    try:
        release_publisher(publisher, log, recorder, ALL_RECORDED)
        test_node.spin_until(lambda: _sent_at(log) >= 200, 60, 'step 200')
        paused = test_node.call(Trigger, '/robbit/recorder/pause')
        assert test_node.call(Trigger, '/robbit/recorder/is_paused').success  # paused
        test_node.spin_until(lambda: _sent_at(log) >= 500, 60, 'step 500')
        resumed = test_node.call(Trigger, '/robbit/recorder/resume')
        assert not test_node.call(Trigger, '/robbit/recorder/is_paused').success
        wait_for_line(log, 'SENT', proc=publisher)
        assert recorder.stop() == 0, recorder.output()
    finally:
        stop(publisher)
    pause_ns = round(float(paused.message.split()[-2]) * 1e9)
    resume_ns = round(float(resumed.message.split()[-2]) * 1e9)
    assert resume_ns - pause_ns >= 200 * STEP_NS  # 300 steps were sent in between
    (messages,) = _file_messages(bag)
    info = bag_info(bag)
    missing_total = 0
    for topic in RELIABLE:
        times = [t for t, _s in messages[topic]]
        sequences = [s for _t, s in messages[topic]]
        gaps = [(a, b) for a, b in itertools.pairwise(times) if b - a > STEP_NS]
        assert len(gaps) == 1, (topic, gaps)  # the pause, and nothing else
        before, after = gaps[0]
        # the gap is the pause: the steps sent before the call written, those after it not
        # (a step's messages still in flight at the call can go either way)
        assert pause_ns - 2 * STEP_NS <= before <= pause_ns, topic
        assert resume_ns <= after <= resume_ns + 2 * STEP_NS, topic
        # sequence numbers run on each side: what is missing was sent during the pause
        cut = times.index(after)
        assert sequences[:cut] == list(range(1, cut + 1)), topic
        assert sequences[cut:] == list(range(sequences[cut], sequences[cut] + len(times) - cut))
        missing_total += sequences[cut] - sequences[cut - 1] - 1
    assert info['recorder']['lost_total'] == 0
    assert info['recorder']['paused_messages'] >= missing_total  # + the best-effort topic's


@pytest.mark.ros
def test_snapshot_holds_the_last_seconds_of_every_topic(ros_processes, test_node, tmp_path):
    from rosgraph_msgs.msg import Clock

    bag = tmp_path / 'snap'
    window = 0.5  # [s] of log time
    recorder = start_recorder(
        ros_processes, bag, snapshot_mode=True, max_cache_duration=window, max_cache_size=0
    )
    publisher, log = start_publisher(tmp_path, '--forever', '--period', '0.002', '--progress')
    clock = []
    test_node.node.create_subscription(Clock, '/clock', clock.append, 100)
    try:
        release_publisher(publisher, log, recorder, ALL_RECORDED)
        test_node.spin_until(lambda: _sent_at(log) >= 1500, 60, 'step 1500')
        before = clock[-1].clock.sec * 10**9 + clock[-1].clock.nanosec
        response = test_node.call(Trigger, '/robbit/recorder/snapshot')
        after = clock[-1].clock.sec * 10**9 + clock[-1].clock.nanosec
        assert response.success, response.message
        assert recorder.stop() == 0, recorder.output()
    finally:
        stop(publisher)
    files = _file_messages(bag)
    assert len(files) == 1, 'one file per snapshot (the empty one after it is dropped)'
    (snapshot,) = files
    assert set(snapshot) == set(ALL_RECORDED)  # every topic
    call_ns = round(float(response.message.split('up to log time ')[1].split()[0]) * 1e9)
    # the snapshot ends at the recorder's clock at the call (DDS brings /clock to the two
    # processes a few ms apart)
    assert before - 20 * STEP_NS <= call_ns <= after
    window_ns = round(window * 1e9)
    for topic, entries in snapshot.items():
        times = [t for t, _s in entries]  # the steps the messages were sent at
        assert call_ns - window_ns <= times[0] and times[-1] <= call_ns + STEP_NS, topic
        if topic in RELIABLE:  # the last N s before the call, +-1 period, every message
            assert times[0] <= call_ns - window_ns + STEP_NS, topic
            assert call_ns - STEP_NS <= times[-1], topic
            sequences = [s for _t, s in entries]
            assert sequences == list(range(sequences[0], sequences[0] + len(sequences))), topic
    assert read_metadata(bag)['message_count'] == sum(len(v) for v in snapshot.values())
    assert call_ns > CLOCK_START_NS


@pytest.mark.ros
def test_topics_by_regex_include_and_exclude(ros_processes, test_node, tmp_path):
    from rclpy.qos import qos_profile_sensor_data
    from test_recorder import TOPICS, msg_class

    for topic, type_name in TOPICS.items():  # every publisher matched: the publisher's READY
        test_node.node.create_subscription(
            msg_class(type_name), topic, lambda _m: None, qos_profile_sensor_data
        )
    bag = tmp_path / 'chosen.mcap'
    recorder = start_recorder(
        ros_processes, bag, regex='^/robbit/(motor|hw)/', exclude_regex='feedback$'
    )
    wanted = ['/robbit/motor/state', '/robbit/motor/torque_setpoint', '/robbit/hw/motor/command']
    wanted.append('/robbit/hw/servo/command')
    publisher, log = start_publisher(tmp_path, '--count', '50')
    try:
        release_publisher(publisher, log, recorder, wanted)
        wait_for_line(log, 'SENT', proc=publisher)
        assert recorder.stop() == 0, recorder.output()
    finally:
        stop(publisher)
    counts = _rosbags_counts(bag)
    assert sorted(counts) == sorted(wanted), counts
    assert all(n == 50 for n in counts.values()), counts
