"""Recorder round trip over DDS: a publisher process, the recorder process, independent readers.

The publisher is this file run as a script (`python test_recorder.py publish ...`): it sends
every robbit_msgs type on its design.md §4 topic plus mocap/pose and /clock, each message filled
with distinct values (robbit_common.testing.filled_message, seed = index), then reports what it
sent.
Reliable topics use a deep publisher history so "sent" means "delivered" (the count test);
mocap/pose is best effort like the real stream, so only its QoS and contents are checked.
The bag is read back by rosbags (AnyReader, no typestore registration) and by mcap_ros2's
decoder, and compared field by field with regenerated messages.
"""

import argparse
import importlib
import json
import os
import pathlib
import signal
import sys
import time

import numpy as np
import pytest

TOPICS = {
    'motor/torque_setpoint': 'robbit_msgs/msg/MotorCommand',
    'motor/state': 'robbit_msgs/msg/MotorState',
    'encoder': 'robbit_msgs/msg/EncoderState',
    'brake/command': 'robbit_msgs/msg/BrakeCommand',
    'brake/events': 'robbit_msgs/msg/BrakeEvent',
    'sim/state': 'robbit_msgs/msg/RobotState',
    'hw/motor/command': 'robbit_msgs/msg/HwMotorCommand',
    'hw/motor/feedback': 'robbit_msgs/msg/HwMotorFeedback',
    'hw/servo/command': 'robbit_msgs/msg/HwServoCommand',
    'gait/metrics': 'robbit_msgs/msg/GaitMetrics',
    'mocap/pose': 'geometry_msgs/msg/PoseStamped',
}
BEST_EFFORT = {'mocap/pose'}
_TESTS_PATH = os.pathsep.join(
    [str(pathlib.Path(__file__).resolve().parents[2] / 'tests'), os.environ.get('PYTHONPATH', '')]
)
CLOCK_START_NS = 1_000_000_000_000  # 1000 s of sim time
STEP_NS = 1_000_000  # 1 ms per published step


def msg_class(type_name):
    package, kind, name = type_name.split('/')
    return getattr(importlib.import_module(f'{package}.{kind}'), name)


def stamp_ns(index, jump_back_at=None):
    """The sim time of the index-th step; from step `jump_back_at` on, the clock starts again
    at CLOCK_START_NS (as when a second sim's /clock joins)."""
    if jump_back_at is not None and index >= jump_back_at:
        index -= jump_back_at
    return CLOCK_START_NS + index * STEP_NS


def expected_message(type_name, index, jump_back_at=None):
    """The index-th message the publisher sends on a topic of this type."""
    from robbit_common.testing import filled_message

    cls = msg_class(type_name)
    if type_name == 'geometry_msgs/msg/PoseStamped':
        msg = cls()
        msg.header.frame_id = 'world'
        msg.pose.position.x = 0.001 * index
        msg.pose.position.z = 0.1 + 0.5**10 * index
        msg.pose.orientation.y = -0.25
        msg.pose.orientation.w = 0.75
    else:
        msg = filled_message(cls, seed=index)
    stamp = stamp_ns(index, jump_back_at)
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
    return msg


# -- the publisher process ----------------------------------------------------------------------


def publish_main(argv):
    import rclpy
    from rclpy.qos import (
        QoSProfile,
        QoSReliabilityPolicy,
        qos_profile_sensor_data,
    )
    from rosgraph_msgs.msg import Clock

    from robbit_common.qos import contract_qos
    from robbit_common.testing import spin_until_stopped

    parser = argparse.ArgumentParser()
    parser.add_argument('--count', type=int, default=100)
    parser.add_argument('--period', type=float, default=0.002)
    parser.add_argument('--forever', action='store_true', help='keep publishing until stopped')
    parser.add_argument('--clock-subscribers', type=int, default=1)
    parser.add_argument('--wait-go', action='store_true', help='after READY, wait for "go"')
    parser.add_argument('--jump-back-at', type=int, help='clock and stamps restart at this step')
    parser.add_argument('--clock-every', type=int, default=1, help='/clock at every Nth step')
    parser.add_argument('--progress', action='store_true', help="'STEP <n>' every 50 steps")
    args = parser.parse_args(argv)

    rclpy.init()
    node = rclpy.create_node('recorder_test_publisher', namespace='/robbit')
    reliable = QoSProfile(depth=1000, reliability=QoSReliabilityPolicy.RELIABLE)
    events = contract_qos('brake/events', 1000)
    publishers = {}
    for topic, type_name in TOPICS.items():
        qos = (
            qos_profile_sensor_data
            if topic in BEST_EFFORT
            else events
            if topic == 'brake/events'
            else reliable
        )
        publishers[topic] = node.create_publisher(msg_class(type_name), topic, qos)
    clock_pub = node.create_publisher(Clock, '/clock', reliable)

    def recorder_ready():
        # /clock: at least the recorder's own (release_publisher waits for its matches)
        return clock_pub.get_subscription_count() >= args.clock_subscribers and all(
            p.get_subscription_count() >= 1 for p in publishers.values()
        )

    while not recorder_ready():
        rclpy.spin_once(node, timeout_sec=0.05)
    print('READY', flush=True)
    if args.wait_go:
        sys.stdin.readline()  # the test says go once the recorder's readers have matched us

    sent = dict.fromkeys(['/clock', *TOPICS], 0)
    index = 0

    def step():
        nonlocal index
        if index >= args.count and not args.forever:
            return
        if index % args.clock_every == 0:
            clock = Clock()
            clock.clock.sec, clock.clock.nanosec = divmod(
                stamp_ns(index, args.jump_back_at), 1_000_000_000
            )
            clock_pub.publish(clock)
            sent['/clock'] += 1
        for topic, type_name in TOPICS.items():
            publishers[topic].publish(expected_message(type_name, index, args.jump_back_at))
            sent[topic] += 1
        index += 1
        if args.forever and index % 50 == 0:
            print(f'SENT_AT {time.time():.6f} {index}', flush=True)
        if args.progress and index % 50 == 0:
            print(f'STEP {index}', flush=True)
        if index == args.count and not args.forever:
            for topic, pub in [*publishers.items(), ('/clock', clock_pub)]:
                if topic not in BEST_EFFORT:
                    pub.wait_for_all_acked(rclpy.duration.Duration(seconds=10))
            print('SENT ' + json.dumps(sent), flush=True)

    node.create_timer(args.period, step)
    spin_until_stopped(node)


# -- helpers ----------------------------------------------------------------------------------


def start_publisher(tmp_path, *args):
    import subprocess

    log = open(tmp_path / 'publisher.log', 'w')  # noqa: SIM115 - closed by the caller's stop
    proc = subprocess.Popen(
        [sys.executable, __file__, 'publish', '--wait-go', *args],
        stdin=subprocess.PIPE,
        stdout=log,
        stderr=subprocess.STDOUT,
        env={**os.environ, 'PYTHONUNBUFFERED': '1', 'PYTHONPATH': _TESTS_PATH},
        start_new_session=True,
    )
    return proc, tmp_path / 'publisher.log'


def release_publisher(publisher, log, recorder, topics):
    """READY (the publisher sees the recorder), then the recorder sees each publisher: go."""
    wait_for_line(log, 'READY', proc=publisher)
    lines = [f'matched 1 publisher(s) on {t}' for t in topics]
    end = time.monotonic() + 30
    while not all(line in recorder.output() for line in lines):
        assert time.monotonic() < end, f'recorder never matched all of {topics}'
        time.sleep(0.05)  # polling the recorder's log for a condition
    publisher.stdin.write(b'go\n')
    publisher.stdin.flush()


ALL_RECORDED = ['/clock', *('/robbit/' + t for t in TOPICS)]


def wait_for_line(path, prefix, timeout=60.0, proc=None):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        for line in pathlib.Path(path).read_text().splitlines():
            if line.startswith(prefix):
                return line[len(prefix) :].strip()
        if proc is not None and proc.poll() is not None:
            break
        time.sleep(0.05)  # polling a log file for a condition, not a fixed wait
    raise AssertionError(f'no {prefix!r} line in {path}:\n{pathlib.Path(path).read_text()}')


def stop(proc):
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(10)
        except Exception:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(5)


def assert_same_fields(decoded, expected, path=''):
    """Every field of a rclpy message equals the decoded object's attribute, recursively."""
    for name in expected.get_fields_and_field_types():
        want = getattr(expected, name)
        got = getattr(decoded, name)
        if hasattr(want, 'get_fields_and_field_types'):
            assert_same_fields(got, want, f'{path}{name}.')
        else:
            assert got == want, f'{path}{name}: {got!r} != {want!r}'


def start_recorder(ros_processes, output, **params):
    return ros_processes(
        'robbit_bringup',
        'recorder',
        args=['--ros-args', '-r', '__ns:=/robbit'],
        params={'output': str(output), 'use_sim_time': True, **params},
    )


# -- tests ------------------------------------------------------------------------------------


@pytest.mark.ros
def test_round_trip_counts_and_fields(ros_processes, tmp_path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.highlevel import AnyReader
    import yaml

    bag = tmp_path / 'round_trip.mcap'
    run_parameters = {'/robbit/sim_node': {'ros__parameters': {'radius': 0.2, 'torque': 0.16}}}
    params_file = tmp_path / 'run.yaml'
    params_file.write_text(yaml.safe_dump(run_parameters))
    recorder = start_recorder(
        ros_processes, bag, run_parameters=str(params_file), compression='lz4'
    )
    count = 120
    publisher, log = start_publisher(tmp_path, '--count', str(count))
    try:
        release_publisher(publisher, log, recorder, ALL_RECORDED)
        sent = json.loads(wait_for_line(log, 'SENT', proc=publisher))
        assert recorder.stop() == 0, recorder.output()
    finally:
        stop(publisher)
    output = recorder.log_path.read_text()  # output() needs the log still open
    assert 'wrote' in output and str(bag) in output, output

    ns = '/robbit/'
    absolute = {('/clock' if t == '/clock' else ns + t): n for t, n in sent.items()}

    # mcap + mcap_ros2: conventions and contents.
    with open(bag, 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        assert header.profile == 'ros2'
        summary = reader.get_summary()
        schemas = {s.name: s for s in summary.schemas.values()}
        assert set(schemas) == {*TOPICS.values(), 'rosgraph_msgs/msg/Clock'}
        assert all(s.encoding == 'ros2msg' for s in schemas.values())
        state_schema = schemas['robbit_msgs/msg/RobotState'].data.decode()
        assert '\nMSG: std_msgs/Header\n' in state_schema
        assert '\nMSG: builtin_interfaces/Time\n' in state_schema
        channels = {c.topic: c for c in summary.channels.values()}
        assert set(channels) == set(absolute)
        for topic, channel in channels.items():
            assert channel.message_encoding == 'cdr'
            assert channel.metadata['topic_type_hash'].startswith('RIHS01_')
            offers = yaml.safe_load(channel.metadata['offered_qos_profiles'])
            want = 'best_effort' if topic == ns + 'mocap/pose' else 'reliable'
            assert [o['reliability'] for o in offers] == [want], topic
        events_qos = yaml.safe_load(channels[ns + 'brake/events'].metadata['offered_qos_profiles'])
        assert events_qos[0]['durability'] == 'transient_local'
        assert summary.chunk_indexes and summary.chunk_indexes[0].compression == 'lz4'
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        assert json.loads(metadata['robbit']['parameters']) == run_parameters
        assert metadata['robbit']['project_version']
        rosbag2 = yaml.safe_load(metadata['rosbag2']['serialized_metadata'])
        assert rosbag2['version'] == 9
        assert rosbag2['message_count'] == sum(summary.statistics.channel_message_counts.values())

        counts = dict.fromkeys(absolute, 0)
        for _schema, channel, message, decoded in reader.iter_decoded_messages():
            topic = channel.topic
            index = counts[topic]
            counts[topic] += 1
            stamp = CLOCK_START_NS + index * STEP_NS
            if topic == '/clock':
                assert (decoded.clock.sec, decoded.clock.nanosec) == divmod(stamp, 10**9)
                assert message.log_time == stamp  # the clock's own value
                continue
            short = topic[len(ns) :]
            if short in BEST_EFFORT:
                continue  # may skip samples: checked through its own index below
            assert_same_fields(decoded, expected_message(TOPICS[short], index))
            assert message.publish_time == stamp  # header.stamp
            # log_time: the latest sim clock when it arrived (publisher sends /clock first).
            assert CLOCK_START_NS <= message.log_time <= CLOCK_START_NS + count * STEP_NS
    for topic, n in absolute.items():
        if topic == ns + 'mocap/pose':
            assert 0 < counts[topic] <= n
        else:
            assert counts[topic] == n, f'{topic}: {counts[topic]} recorded, {n} sent'

    # rosbags: bare file, definitions from the file only.
    with AnyReader([bag]) as reader:
        seen = dict.fromkeys(absolute, 0)
        for connection, timestamp, raw in reader.messages():
            decoded = reader.deserialize(raw, connection.msgtype)
            topic = connection.topic
            seen[topic] += 1
            if topic == '/clock' or topic[len(ns) :] in BEST_EFFORT:
                if topic == ns + 'mocap/pose':
                    index = round(decoded.pose.position.x / 0.001)
                    assert_same_fields(decoded, expected_message(connection.msgtype, index))
                continue
            assert_same_fields(decoded, expected_message(connection.msgtype, seen[topic] - 1))
            assert timestamp >= CLOCK_START_NS
        assert seen == counts


@pytest.mark.ros
def test_kill_9_leaves_a_salvageable_file(ros_processes, tmp_path):
    from robbit_bag.reader import BagError, read_bag, salvage_file

    bag = tmp_path / 'killed.mcap'
    flush_period = 0.2
    recorder = start_recorder(ros_processes, bag, flush_period=flush_period)
    publisher, log = start_publisher(tmp_path, '--forever', '--period', '0.004')
    try:
        release_publisher(publisher, log, recorder, ALL_RECORDED)
        # Publish for a while (about 2 s of messages), then kill the recorder hard.
        end = time.monotonic() + 30
        while time.monotonic() < end:
            lines = [ln for ln in log.read_text().splitlines() if ln.startswith('SENT_AT')]
            if lines and int(lines[-1].split()[2]) >= 500:
                break
            time.sleep(0.05)  # polling the publisher's progress
        os.killpg(recorder.proc.pid, signal.SIGKILL)
        recorder.proc.wait(5)
        killed_at = time.time()
        stop(publisher)
    finally:
        stop(publisher)
    progress = [ln.split() for ln in log.read_text().splitlines() if ln.startswith('SENT_AT')]
    # Steps published more than one flush period (plus scheduling slack) before the kill.
    slack = 0.5  # a flush timer tick can be late by this much on 2 loaded cores
    old_steps = max(int(n) for _, t, n in progress if float(t) < killed_at - flush_period - slack)

    with pytest.raises(BagError, match='salvage'):
        read_bag(bag)
    run = read_bag(bag, salvage=True)
    assert run.salvage is not None and run.salvage['truncated']
    assert run.salvage['bytes_lost'] >= 0
    for topic in ('/robbit/sim/state', '/robbit/encoder', '/robbit/brake/events'):
        recovered = run.count(topic)
        assert recovered >= old_steps, f'{topic}: {recovered} recovered < {old_steps} old'
        # Nothing invented, in order: the i-th message is the i-th sent.
        stamps = run.topic(topic).stamp_ns
        assert (stamps == CLOCK_START_NS + STEP_NS * np.arange(recovered)).all(), topic

    # The rewritten file is a valid bag for every reader.
    from rosbags.highlevel import AnyReader

    fixed = tmp_path / 'fixed.mcap'
    info = salvage_file(bag, fixed)
    assert info['messages'] >= old_steps * (len(TOPICS) + 1) - 100
    with AnyReader([fixed]) as reader:
        assert sum(1 for _ in reader.messages()) == info['messages']


@pytest.mark.ros
def test_a_clock_that_jumps_back_keeps_every_topic_in_arrival_order(ros_processes, tmp_path):
    """/clock at 100 Hz, stamps at 1 kHz (so they run up to 9 ms ahead of the clock, as in the
    stack), and after 35 steps clock and stamps restart 35 ms back (a second sim's /clock
    joining). A topic's log times do not go back with them, so a reader in log-time order gets each
    topic in the order it was sent: the last message read is the last one sent (the fault
    suite read a stopped run's last torque setpoint this way, and got an older one)."""
    from rosbags.highlevel import AnyReader

    count, jump, every = 60, 35, 10
    bag = tmp_path / 'jump.mcap'
    recorder = start_recorder(ros_processes, bag)
    publisher, log = start_publisher(
        tmp_path, '--count', str(count), '--jump-back-at', str(jump), '--clock-every', str(every)
    )
    try:
        release_publisher(publisher, log, recorder, ALL_RECORDED)
        wait_for_line(log, 'SENT', proc=publisher)
        assert recorder.stop() == 0
    finally:
        stop(publisher)
    sent_stamps = [stamp_ns(i, jump) for i in range(count)]
    stamps, log_times = {}, {}
    with AnyReader([bag]) as reader:
        for conn, t, raw in reader.messages():
            if conn.topic.removeprefix('/robbit/') in BEST_EFFORT:
                continue
            msg = reader.deserialize(raw, conn.msgtype)
            time_ = msg.clock if conn.topic == '/clock' else msg.header.stamp
            stamps.setdefault(conn.topic, []).append(time_.sec * 1_000_000_000 + time_.nanosec)
            log_times.setdefault(conn.topic, []).append(t)
    assert set(stamps) == set(ALL_RECORDED) - {'/robbit/' + t for t in BEST_EFFORT}
    assert stamps.pop('/clock') == sent_stamps[::every]
    for topic, got in stamps.items():
        assert got == sent_stamps, f'{topic}: read in another order than sent'
        assert np.all(np.diff(log_times[topic]) >= 0), topic


@pytest.mark.ros
def test_every_topic_in_system_time(ros_processes, tmp_path):
    """topics '*' and use_sim_time false: log_time is rmw's receive time (system clock)."""
    from rosbags.highlevel import AnyReader

    bag = tmp_path / 'wall.mcap'
    before = time.time_ns()
    recorder = start_recorder(ros_processes, bag, use_sim_time=False, topics=["'*'"])
    publisher, log = start_publisher(tmp_path, '--count', '30', '--clock-subscribers', '1')
    try:
        release_publisher(publisher, log, recorder, ALL_RECORDED)
        sent = json.loads(wait_for_line(log, 'SENT', proc=publisher))
        assert recorder.stop() == 0
    finally:
        stop(publisher)
    after = time.time_ns()
    with AnyReader([bag]) as reader:
        topics = {c.topic for c in reader.connections}
        assert {'/robbit/' + t for t in TOPICS} | {'/clock'} <= topics
        assert '/rosout' not in topics
        counts = dict.fromkeys(topics, 0)
        for conn, t, _ in reader.messages():
            counts[conn.topic] += 1
            assert before < t < after
    assert counts['/robbit/sim/state'] == sent['sim/state']


@pytest.mark.ros
def test_publisher_qos_other_than_design_is_followed(ros_processes, test_node, tmp_path):
    """brake/command offered best effort (design.md §4: reliable): the recorder resubscribes."""
    from rclpy.qos import qos_profile_sensor_data
    from rosbags.highlevel import AnyReader
    import yaml

    from robbit_msgs.msg import BrakeCommand

    bag = tmp_path / 'qos.mcap'
    recorder = start_recorder(ros_processes, bag, use_sim_time=False)
    pub = test_node.node.create_publisher(BrakeCommand, 'brake/command', qos_profile_sensor_data)
    test_node.wait_for_subscribers(pub)
    for i in range(20):
        pub.publish(BrakeCommand(engage=bool(i % 2)))
    test_node.spin_until(
        lambda: 'recording /robbit/brake/command' in recorder.output(),
        what='the recorder to register brake/command',
    )
    assert recorder.stop() == 0
    assert 'resubscribing' in recorder.log_path.read_text()
    from mcap.reader import make_reader

    with open(bag, 'rb') as f:
        channels = make_reader(f).get_summary().channels.values()
        (channel,) = [c for c in channels if c.topic == '/robbit/brake/command']
        offers = yaml.safe_load(channel.metadata['offered_qos_profiles'])
    assert [o['reliability'] for o in offers] == ['best_effort']
    with AnyReader([bag]) as reader:
        (conn,) = [c for c in reader.connections if c.topic == '/robbit/brake/command']
        engaged = [
            reader.deserialize(raw, conn.msgtype).engage for _, _, raw in reader.messages([conn])
        ]
    assert 0 < len(engaged) <= 20  # best effort: delivery is not promised


@pytest.mark.ros
def test_existing_output_is_refused(ros_processes, tmp_path):
    bag = tmp_path / 'exists.mcap'
    bag.write_bytes(b'keep me')
    recorder = start_recorder(ros_processes, bag)
    recorder.proc.wait(30)
    assert recorder.proc.returncode == 1
    assert 'exists' in recorder.log_path.read_text()
    assert bag.read_bytes() == b'keep me'


if __name__ == '__main__':
    if sys.argv[1:2] == ['publish']:
        publish_main(sys.argv[2:])
