"""replay's rosbag2 player features over DDS: start offset, playback duration, remap, --clock,
start paused, the services (~/pause ... ~/seek, ~/play_next, ~/set_rate) and the keys on a real
pseudo-terminal. The replay is its own process; the bag is a 1 kHz sim/state stream whose
stamps equal its log times, so a received message tells where the player is."""

import itertools
import os
import pty
import subprocess
import time

from builtin_interfaces.msg import Time
import pytest
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from std_srvs.srv import Trigger

from robbit_bag.split_writer import SplitBagWriter
from robbit_bag.writer import qos_dict
from robbit_common.testing import resolve_executable
from robbit_msgs.msg import RobotState
from robbit_msgs.srv import Seek, SetRate

pytestmark = pytest.mark.ros
START_NS = 100 * 10**9  # the bag's first log time
PERIOD_NS = 1_000_000
COUNT = 3000  # 3 s
RELIABLE = QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE)


@pytest.fixture(scope='module')
def bag(tmp_path_factory):
    """A split bag directory (two files): the player reads it as one bag."""
    from rclpy.serialization import serialize_message

    path = tmp_path_factory.mktemp('play') / 'states'
    writer = SplitBagWriter(path, max_bag_duration=1.5)
    writer.add_topic('/robbit/sim/state', 'robbit_msgs/msg/RobotState', [qos_dict()])
    for k in range(COUNT):
        t = START_NS + k * PERIOD_NS
        msg = RobotState(x=k * 1e-3)
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t, 10**9)
        writer.write('/robbit/sim/state', serialize_message(msg), t, t)
    writer.close()
    return path


def stamp(msg) -> int:
    return msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec


def start_replay(ros_processes, bag, *args):
    return ros_processes('robbit_analysis', 'replay', args=[str(bag), *args])


def test_start_paused_play_next_seek_rate_and_resume(ros_processes, test_node, bag):
    got = []
    test_node.node.create_subscription(RobotState, 'sim/state', got.append, RELIABLE)
    replay = start_replay(ros_processes, bag, '--start-paused', '--start-offset', '1.0')
    assert test_node.call(Trigger, '/replay/is_paused').success
    test_node.spin_for(0.5)
    assert not got  # paused: nothing
    assert test_node.call(Trigger, '/replay/play_next').success
    test_node.spin_until(lambda: got, 10, 'the next message')
    # the start offset lands within one period
    assert START_NS + 10**9 <= stamp(got[0]) < START_NS + 10**9 + PERIOD_NS
    target = START_NS + 2_500_000_000 + 400_000  # between two messages
    seek = Seek.Request(time=Time(sec=target // 10**9, nanosec=target % 10**9))
    assert test_node.call(Seek, '/replay/seek', seek).success
    outside = Seek.Request(time=Time(sec=1))
    assert not test_node.call(Seek, '/replay/seek', outside).success
    assert test_node.call(Trigger, '/replay/play_next').success
    test_node.spin_until(lambda: len(got) == 2, 10, 'the message after the seek')
    assert target <= stamp(got[1]) < target + PERIOD_NS  # the seek lands within one period
    assert not test_node.call(SetRate, '/replay/set_rate', SetRate.Request(rate=0.0)).success
    assert test_node.call(SetRate, '/replay/set_rate', SetRate.Request(rate=2.0)).success
    began = time.monotonic()
    assert test_node.call(Trigger, '/replay/resume').success
    test_node.spin_until(lambda: stamp(got[-1]) == START_NS + (COUNT - 1) * PERIOD_NS, 20, 'end')
    took = time.monotonic() - began
    assert 0.4 / 2.0 * 0.8 < took < 10.0  # 0.5 s of bag at rate 2, loosely (a shared host)
    stamps = [stamp(m) for m in got[1:]]
    assert stamps == list(range(stamp(got[1]), START_NS + COUNT * PERIOD_NS, PERIOD_NS))
    test_node.spin_until(lambda: not replay.alive(), 20, 'the replay to end')
    assert replay.proc.returncode == 0, replay.output()


def test_duration_remap_and_clock_rate(ros_processes, test_node, bag):
    old, new, clocks = [], [], []
    test_node.node.create_subscription(RobotState, 'sim/state', old.append, RELIABLE)
    test_node.node.create_subscription(RobotState, 'replayed/state', new.append, RELIABLE)
    test_node.node.create_subscription(Clock, '/clock', clocks.append, RELIABLE)
    replay = start_replay(
        ros_processes, bag,
        '--start-offset', '0.5', '--playback-duration', '0.25', '--clock', '200',
        '--remap', '/robbit/sim/state:=/robbit/replayed/state',
        '--wait-for', 'replayed/state',
    )  # fmt: skip
    test_node.spin_until(lambda: not replay.alive(), 30, 'the replay to end')
    assert replay.proc.returncode == 0, replay.output()
    test_node.spin_until(lambda: len(new) == 251, 10, 'every replayed message')
    assert not old  # --remap renames in the output
    first = START_NS + 500 * PERIOD_NS
    assert [stamp(m) for m in new] == [first + k * PERIOD_NS for k in range(251)]
    # --clock 200: /clock from the playback time every 5 ms of wall time at rate 1
    times = [c.clock.sec * 10**9 + c.clock.nanosec for c in clocks]
    steps = [b - a for a, b in itertools.pairwise(times) if b > a]
    assert times == sorted(times) and len(times) >= 20
    assert sorted(steps)[len(steps) // 2] == pytest.approx(5_000_000, rel=0.5)


def test_keys_on_a_terminal_pause_and_resume(test_node, bag, tmp_path):
    got = []
    test_node.node.create_subscription(RobotState, 'sim/state', got.append, RELIABLE)
    controller, terminal = pty.openpty()
    replay = subprocess.Popen(
        [str(resolve_executable('robbit_analysis', 'replay')), str(bag), '--start-paused'],
        stdin=terminal,
        stdout=terminal,
        stderr=subprocess.STDOUT,
        env={**os.environ, 'PYTHONUNBUFFERED': '1'},
    )
    os.close(terminal)
    try:
        assert test_node.call(Trigger, '/replay/is_paused').success
        os.write(controller, b'\x1b[C')  # right arrow: one message
        test_node.spin_until(lambda: len(got) == 1, 10, 'one message by the right arrow')
        assert stamp(got[0]) == START_NS
        os.write(controller, b' ')  # space: play
        test_node.spin_until(lambda: len(got) > 100, 10, 'playing after the space key')
        os.write(controller, b' ')  # space: pause
        test_node.spin_until(
            lambda: test_node.call(Trigger, '/replay/is_paused').success, 10, 'paused by space'
        )
        test_node.spin_for(0.3)
        count = len(got)
        test_node.spin_for(0.5)
        assert len(got) == count  # paused
    finally:
        replay.terminate()
        try:
            replay.wait(10)
        except subprocess.TimeoutExpired:
            replay.kill()
            replay.wait(5)
        os.close(controller)
