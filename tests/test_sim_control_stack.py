"""Simulation control of a whole running stack, as a user drives it: ~/pause for 5 s in a realtime
run (issue 23: no trip, sim time frozen, the run goes on) and 1000 steps from paused in lockstep
(exactly 1000 feedback periods, each answered), checked in the run summary and in the bag.

The test's node lives in the root namespace: the stack refuses a domain that already has
nodes in /robbit.
"""

import json
import pathlib
import subprocess

import pytest
from rosgraph_msgs.msg import Clock
from std_srvs.srv import Trigger

from robbit_common.testing import TestNode, resolve_executable
from robbit_msgs.srv import StepSimulation
from robbit_sim.sim_params import SIM_SPECS, defaults

pytestmark = pytest.mark.ros


class RootNode(TestNode):
    """TestNode outside /robbit."""

    def __init__(self):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self._rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node('sim_control_test', namespace='/', context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)


def start_stack(tmp_path, *args):
    cmd = [
        str(resolve_executable('robbit_bringup', 'stack')),
        '--runs-dir', str(tmp_path), '--name', 'run',
        '--summary-json', str(tmp_path / 'run.json'), *args,
    ]  # fmt: skip
    log = open(tmp_path / 'stack.log', 'w')  # noqa: SIM115 - the child keeps it
    return subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, text=True)


def ns(msg) -> int:
    return msg.clock.sec * 1_000_000_000 + msg.clock.nanosec


@pytest.fixture
def root_node():
    node = RootNode()
    yield node
    node.close()


def _finish(stack, tmp_path, node=None) -> dict:
    try:
        if node is not None:  # its subscriptions keep taking the nodes' last reports
            node.spin_until(lambda: stack.poll() is not None, 120, 'the stack to end')
        stack.wait(120)
    finally:
        if stack.poll() is None:
            stack.kill()
    output = pathlib.Path(tmp_path / 'stack.log').read_text()
    assert stack.returncode == 0, output[-3000:]
    return json.loads((tmp_path / 'run.json').read_text())


@pytest.mark.slow
def test_a_5_s_pause_of_a_realtime_run_trips_nothing_and_the_run_goes_on(tmp_path, root_node):
    from diagnostic_msgs.msg import DiagnosticArray

    from robbit_common.diagnostics import parse_array

    stack = start_stack(tmp_path, '--duration', '6')
    clock, sim_reports = [], []

    def on_report(msg):
        sim_reports.extend(e for n, e in parse_array(msg).items() if n == '/robbit/sim_node')

    root_node.node.create_subscription(Clock, '/clock', clock.append, 100)
    root_node.node.create_subscription(DiagnosticArray, '/diagnostics', on_report, 50)
    try:
        root_node.spin_until(lambda: clock and ns(clock[-1]) > 2 * 10**9, 90, '2 s of sim time')
        paused = root_node.call(Trigger, '/robbit/sim_node/pause')
        assert paused.success, paused.message
        at = round(float(paused.message.split()[-2]) * 1e9)
        root_node.spin_for(5.0)
        assert ns(clock[-1]) == at, 'sim time moved while paused'
        assert sim_reports[-1]['paused'] == 'yes'  # its /diagnostics report says so
        # a step from paused in realtime pacing: paced from its start (no slip of the pause)
        request = StepSimulation.Request(steps=200)
        done = root_node.call(StepSimulation, '/robbit/sim_node/step_simulation', request, 60)
        assert done.success, done.status_message
        resumed = root_node.call(Trigger, '/robbit/sim_node/resume')
        assert resumed.success
        summary = _finish(stack, tmp_path, root_node)
    finally:
        if stack.poll() is None:
            stack.kill()
    health = summary['health']
    assert health['watchdog_trips'] == 0 and health['stale_encoder_trips'] == 0, health
    assert health.get('wall_watchdog_trips', 0) == 0, health
    assert summary['sim_time'] >= 6.0 and summary['hops'] >= 15  # the run went on
    # the 5 s paused are in the run's wall time; the sim time may be ahead of the wall time
    # by what the pacer caught up (a lag at the summary's start, at most realtime_max_lag)
    max_lag = defaults(SIM_SPECS)['realtime_max_lag']
    assert summary['wall_time'] >= summary['sim_time'] + 5.0 - max_lag, summary
    log = (tmp_path / 'run.logs' / 'sim_node.log').read_text()
    assert 'paused 1 time(s) for 5.' in log
    # the real-time factor it reports leaves the 5 s paused out: with the pause counted it is
    # the summary's (sim time / wall time); without, at least a quarter higher whatever the
    # host's load (6 s of sim, ~5.2 s paused)
    final = [r for r in sim_reports if r.get('final')] or sim_reports
    assert final[-1]['real-time factor'] > 1.25 * summary['realtime_factor'], (final[-1], summary)
    assert final[-1]['stepped periods'] == 200, final[-1]
    # the step from the pause is paced from its start: the pause is no slip (a loaded host may
    # still make the sim slip, by less than the 5 s paused)
    assert final[-1]['slipped [ms]'] < 4500, final[-1]


@pytest.mark.slow
def test_1000_steps_from_paused_in_lockstep_are_1000_answered_periods(tmp_path, root_node):
    from rosbags.highlevel import AnyReader

    stack = start_stack(tmp_path, '--duration', '4', '--pacing', 'lockstep')
    clock = []
    root_node.node.create_subscription(Clock, '/clock', clock.append, 100)
    try:
        root_node.spin_until(lambda: clock and ns(clock[-1]) > 10**9, 90, '1 s of sim time')
        paused = root_node.call(Trigger, '/robbit/sim_node/pause')
        at = round(float(paused.message.split()[-2]) * 1e9)
        request = StepSimulation.Request(steps=1000)
        done = root_node.call(StepSimulation, '/robbit/sim_node/step_simulation', request, 120)
        assert done.success, done.status_message
        root_node.spin_until(lambda: ns(clock[-1]) == at + 10**9, 10, '/clock after the steps')
        root_node.spin_for(0.5)
        assert ns(clock[-1]) == at + 10**9  # exactly 1000 periods of 1 ms, then still
        assert root_node.call(Trigger, '/robbit/sim_node/resume').success
        summary = _finish(stack, tmp_path)
    finally:
        if stack.poll() is None:
            stack.kill()
    assert summary['health']['watchdog_trips'] == 0
    feedback, commands = [], set()
    with AnyReader([tmp_path / 'run.mcap']) as reader:
        for connection, _t, raw in reader.messages():
            if connection.topic not in ('/robbit/hw/motor/feedback', '/robbit/hw/motor/command'):
                continue
            stamp = reader.deserialize(raw, connection.msgtype).header.stamp
            t = stamp.sec * 1_000_000_000 + stamp.nanosec
            if at <= t < at + 10**9:
                if connection.topic.endswith('feedback'):
                    feedback.append(t)
                else:
                    commands.add(t)
    assert feedback == [at + k * 1_000_000 for k in range(1000)]  # each period once
    assert commands == set(feedback)  # and each sample answered by motor_driver
    assert (
        'lockstep: no hw/motor/command' not in (tmp_path / 'run.logs' / 'sim_node.log').read_text()
    )
