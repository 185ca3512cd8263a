"""sim_node as its own process over DDS: /clock, rates in sim time, reset, bad commands, lockstep.

The test process plays the controller where one is needed (it publishes hw/* commands the
way motor_driver and the servo link do: reliable, device units, stamped with the feedback's
stamp). Nothing is mocked.
"""

import itertools
import math

import pytest
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from rosgraph_msgs.msg import Clock
from std_srvs.srv import Trigger

from robbit_msgs.msg import HwMotorCommand, HwMotorFeedback, HwServoCommand, RobotState
from robbit_sim.physics import RobotParams

pytestmark = pytest.mark.ros

NS = ['--ros-args', '-r', '__ns:=/robbit']
RELIABLE = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
BEST_EFFORT_DEEP = QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT)


def stamp_s(stamp):
    return stamp.sec + stamp.nanosec * 1e-9


class Recorder:
    """Subscriptions on /clock, hw/motor/feedback and sim/state that keep everything."""

    def __init__(self, test_node):
        node = test_node.node
        self.clock, self.feedback, self.state = [], [], []
        self.subs = [
            node.create_subscription(Clock, '/clock', self.clock.append, RELIABLE),
            node.create_subscription(
                HwMotorFeedback, 'hw/motor/feedback', self.feedback.append, BEST_EFFORT_DEEP
            ),
            node.create_subscription(RobotState, 'sim/state', self.state.append, RELIABLE),
        ]

    def wait_connected(self, test_node):
        for sub in self.subs:
            test_node.wait_for_publishers(sub)


def start_sim(ros_processes, **params):
    return ros_processes('robbit_sim', 'sim_node', NS, params={'rtf_log_period': 0.0, **params})


def command_publishers(test_node):
    node = test_node.node
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    motor = node.create_publisher(HwMotorCommand, 'hw/motor/command', qos)
    servo = node.create_publisher(HwServoCommand, 'hw/servo/command', qos)
    return motor, servo


def test_clock_advances_and_rates_are_nominal_in_sim_time(ros_processes, test_node):
    rec = Recorder(test_node)
    sim = start_sim(ros_processes, pacing='realtime', realtime_factor=0.5)
    rec.wait_connected(test_node)
    test_node.spin_until(
        lambda: len(rec.clock) > 1 and stamp_s(rec.clock[-1].clock) > 1.2,
        timeout=30,
        what='1.2 s of sim time',
    )
    assert sim.alive()
    times = [stamp_s(c.clock) for c in rec.clock]
    assert all(b > a for a, b in itertools.pairwise(times)), '/clock must increase strictly'
    # count each stream against its own stamps over a whole window of sim time
    for name, msgs, nominal in (
        ('/clock', [stamp_s(c.clock) for c in rec.clock], 1000.0),
        ('hw/motor/feedback', [stamp_s(m.header.stamp) for m in rec.feedback], 1000.0),
        ('sim/state', [stamp_s(m.header.stamp) for m in rec.state], 1000.0),
    ):
        window = [t for t in msgs if 0.2 <= t - msgs[0] <= 1.0]
        rate = (len(window) - 1) / (window[-1] - window[0])
        # every gap is a whole number of periods (a best-effort drop on a loaded host shows
        # as a 2 ms gap, never as an off-grid stamp)
        gaps = {round((b - a) * nominal, 6) for a, b in itertools.pairwise(window)}
        assert gaps <= {float(n) for n in range(1, 50)}, f'{name}: gaps {sorted(gaps)[:5]}'
        assert rate == pytest.approx(nominal, rel=0.05), f'{name}: {rate:.1f} Hz'
    # starts at rest: the first state is the rest posture
    first = rec.state[0]
    p = RobotParams()
    assert first.x == 0.0 and first.phi == 0.0 and first.x_dot == 0.0
    assert first.y == pytest.approx(p.radius - p.eccentricity)
    assert rec.feedback[0].current_ma == 0 and rec.feedback[0].velocity_rpm == 0


def test_reset_returns_to_rest_without_rewinding_the_clock(ros_processes, test_node):
    rec = Recorder(test_node)
    motor, _ = command_publishers(test_node)
    client = test_node.node.create_client(Trigger, 'sim_node/reset')
    start_sim(ros_processes, pacing='realtime', realtime_factor=2.0)
    rec.wait_connected(test_node)
    test_node.wait_for_subscribers(motor)
    command = HwMotorCommand(current_ma=2500)
    motor.publish(command)
    test_node.spin_until(
        lambda: rec.state and abs(rec.state[-1].flywheel_velocity) > 20.0,
        timeout=30,
        what='the flywheel spinning up',
    )
    moving = rec.state[-1]
    assert moving.energy > 0.01
    assert client.wait_for_service(timeout_sec=10.0)
    future = client.call_async(Trigger.Request())
    test_node.spin_until(future.done, timeout=10, what='~/reset response')
    assert future.result().success, future.result().message
    before = len(rec.state)

    def at_rest(s):
        return s.x == 0.0 and s.phi == 0.0 and s.flywheel_velocity == 0.0 and s.x_dot == 0.0

    test_node.spin_until(
        lambda: any(at_rest(s) for s in rec.state[before:]), timeout=10, what='rest'
    )
    index = next(i for i in range(before, len(rec.state)) if at_rest(rec.state[i]))
    rest = rec.state[index]
    assert rest.y == pytest.approx(RobotParams().radius - RobotParams().eccentricity)
    assert rest.energy == pytest.approx(0.0, abs=1e-12)
    # not rewound (the rest state may carry the very stamp of the reset period)
    assert stamp_s(rest.header.stamp) >= stamp_s(moving.header.stamp)
    # the EPOS2 came back at zero current: the robot stays at rest
    test_node.spin_until(lambda: len(rec.state) > index + 100, timeout=10, what='100 states')
    for s in rec.state[index : index + 100]:
        assert abs(s.x) < 1e-9 and abs(s.phi) < 1e-9 and abs(s.flywheel_velocity) < 1e-9
    clock = [stamp_s(c.clock) for c in rec.clock]
    assert all(b >= a for a, b in itertools.pairwise(clock)), '/clock went back at the reset'


def test_bad_hardware_commands_are_survived(ros_processes, test_node):
    rec = Recorder(test_node)
    motor, servo = command_publishers(test_node)
    sim = start_sim(ros_processes, pacing='realtime', realtime_factor=2.0)
    rec.wait_connected(test_node)
    test_node.wait_for_subscribers(motor)
    test_node.wait_for_subscribers(servo)
    for current in (2**31 - 1, -(2**31), 0):
        motor.publish(HwMotorCommand(current_ma=current))
    for pulse in (0, 65535, 2600, 999):
        servo.publish(HwServoCommand(pulse_us=pulse))
    motor.publish(HwMotorCommand(current_ma=10**9))  # clamped to the 5 A limit
    n = len(rec.feedback)
    test_node.spin_until(lambda: len(rec.feedback) > n + 300, timeout=20, what='feedback')
    assert sim.alive()
    currents = [f.current_ma for f in rec.feedback[n:]]
    assert max(abs(c) for c in currents) <= 5000
    assert max(currents) > 4900  # the clamped command did drive the motor
    # no servo command was valid: the brake never locked
    assert not any(s.brake_locked for s in rec.state)
    log = sim.output()
    assert 'clamped' in log and 'ignored' in log
    assert 'Traceback' not in log


def test_invalid_physics_parameters_are_refused_with_the_reason(ros_processes):
    sim = start_sim(ros_processes, **{'physics.radius': 0.05})  # R < a = 0.1
    assert sim.proc.wait(30) != 0
    assert 'radius > eccentricity' in sim.log_path.read_text()


def test_ellipse_foot_is_selected_by_parameter(ros_processes, test_node):
    # physics.shape picks the foot: at rest the CoM stands B - a high (not R - a), and the
    # motor rolls the ellipse forward; an unstable ellipse stops the node with the reason
    rec = Recorder(test_node)
    motor, _ = command_publishers(test_node)
    start_sim(ros_processes, pacing='realtime', realtime_factor=2.0,
              **{'physics.shape': 'ellipse:0.24:0.18'})  # fmt: skip
    rec.wait_connected(test_node)
    test_node.spin_until(lambda: rec.state, timeout=30, what='a state')
    assert rec.state[0].y == pytest.approx(0.18 - RobotParams().eccentricity, abs=1e-9)
    test_node.wait_for_subscribers(motor)
    motor.publish(HwMotorCommand(current_ma=2500))
    test_node.spin_until(
        lambda: rec.state and rec.state[-1].phi < -0.05, timeout=30, what='the body rolling'
    )
    assert rec.state[-1].x > 0.0
    bad = start_sim(ros_processes, **{'physics.shape': 'ellipse:0.1:0.3'})
    assert bad.proc.wait(30) != 0
    assert 'rest posture is unstable' in bad.log_path.read_text()


def test_pacing_parameter_rejects_unknown_modes(ros_processes, test_node):
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    start_sim(ros_processes, pacing='max')
    client = AsyncParameterClient(test_node.node, 'sim_node')
    assert client.wait_for_services(timeout_sec=15.0)
    future = client.set_parameters([Parameter('pacing', value='warp')])
    test_node.spin_until(future.done, timeout=10, what='set_parameters')
    result = future.result().results[0]
    assert not result.successful and 'pacing' in result.reason
    future = client.set_parameters([Parameter('physics.radius', value=0.3)])
    test_node.spin_until(future.done, timeout=10, what='set_parameters')
    assert not future.result().results[0].successful  # read-only physical constant


def run_lockstep_controller(ros_processes, test_node, periods, timeout=2.0):
    """Answer each feedback with a current computed from it; returns the feedback stream."""
    node = test_node.node
    motor, servo = command_publishers(test_node)
    answered = {}
    feedback = []

    def on_feedback(msg):
        key = (msg.header.stamp.sec, msg.header.stamp.nanosec)
        if key in answered:
            # a resend: the first answer may have gone out before our publisher had matched
            # the sim's subscription; answer again, as motor_driver answers every sample
            cmd = HwMotorCommand(current_ma=answered[key])
            cmd.header.stamp = msg.header.stamp
            motor.publish(cmd)
            return
        feedback.append(msg)
        k = len(feedback) - 1
        # a deterministic bang-bang law on the motor position: output depends on input only
        current = 3000 if msg.position_counts < 2000 else -1500
        cmd = HwMotorCommand(current_ma=current)
        cmd.header.stamp = msg.header.stamp
        if k == 120:  # engage, then release the brake, stamped like the servo link does
            servo.publish(HwServoCommand(header=cmd.header, pulse_us=1600))
        if k == 260:
            servo.publish(HwServoCommand(header=cmd.header, pulse_us=1500))
        answered[key] = current
        motor.publish(cmd)

    sub = node.create_subscription(
        HwMotorFeedback, 'hw/motor/feedback', on_feedback, qos_profile_sensor_data
    )
    states = []
    state_sub = node.create_subscription(RobotState, 'sim/state', states.append, RELIABLE)
    sim = start_sim(ros_processes, pacing='lockstep', lockstep_timeout=timeout)
    test_node.spin_until(lambda: len(feedback) >= periods, timeout=60, what='lockstep periods')
    sim.stop()
    node.destroy_subscription(sub)
    node.destroy_subscription(state_sub)
    node.destroy_publisher(motor)
    node.destroy_publisher(servo)
    return feedback[:periods], states, sim


def test_lockstep_is_deterministic_and_waits_for_the_stamped_command(ros_processes, test_node):
    periods = 400
    first, states, sim = run_lockstep_controller(ros_processes, test_node, periods)
    second, _, _ = run_lockstep_controller(ros_processes, test_node, periods)
    # every period boundary appears once, 1 ms apart: nothing advanced without its command
    for run in (first, second):
        stamps = [round(stamp_s(f.header.stamp) * 1e6) for f in run]
        assert stamps == [1000 * k for k in range(periods)]
    as_tuple = [(f.position_counts, f.velocity_rpm, f.current_ma) for f in first]
    assert as_tuple == [(f.position_counts, f.velocity_rpm, f.current_ma) for f in second]
    assert max(f.position_counts for f in first) > 1000  # the controller really drove it
    assert any(s.brake_locked for s in states)  # and the servo command reached the brake
    assert 'lockstep: no hw/motor/command' not in sim.log_path.read_text()


def test_lockstep_times_out_logs_and_proceeds(ros_processes, test_node):
    rec = Recorder(test_node)
    command_publishers(test_node)  # a controller that is connected but never answers
    sim = start_sim(ros_processes, pacing='lockstep', lockstep_timeout=0.2)
    rec.wait_connected(test_node)
    # each period takes one timeout, then the sim proceeds
    test_node.spin_until(
        lambda: rec.clock and stamp_s(rec.clock[-1].clock) >= 0.003, timeout=20, what='3 ms'
    )
    assert math.isclose(stamp_s(rec.clock[-1].clock) % 0.001, 0.0, abs_tol=1e-9)
    assert sim.alive()
    sim.stop()
    assert 'lockstep: no hw/motor/command stamped 0.000 s within 0.2 s' in sim.log_path.read_text()


def test_a_stall_of_the_sim_is_caught_up_gradually_not_in_a_burst(ros_processes, test_node):
    """Issue 22: realtime, sim_node stopped for 70 ms (SIGSTOP/SIGCONT, four times). Measured
    with the samples' source timestamps (the wall time the sim wrote each, so the test's own
    scheduling does not enter): no 20 ms of the sim's wall time carries much more than
    20 ms x realtime_catchup of sim time. The old pacer stepped the 70 ms it owed within a
    millisecond or two, a burst the controllers' sim-time watchdogs tripped on."""
    import os
    import signal
    import time

    from robbit_common.polled import PolledGroup, never_dispatched, take_all
    from robbit_common.testing import seconds

    proc = start_sim(ros_processes, pacing='realtime')
    qos = QoSProfile(depth=5000, reliability=ReliabilityPolicy.BEST_EFFORT)
    sub = test_node.node.create_subscription(
        HwMotorFeedback, 'hw/motor/feedback', never_dispatched, qos,
        callback_group=PolledGroup(),
    )  # fmt: skip
    test_node.wait_for_publishers(sub)
    samples = []  # (source wall time [s], sim stamp [s])

    def take():
        for msg, info in take_all(sub, raw=True):
            samples.append((info['source_timestamp'] * 1e-9, seconds(msg.header.stamp)))

    end = time.monotonic() + 30
    while len(samples) < 500:  # running on the clock first
        assert time.monotonic() < end, 'no samples'
        test_node.spin_for(0.05)
        take()
    for _ in range(4):
        os.kill(proc.proc.pid, signal.SIGSTOP)
        time.sleep(0.07)
        os.kill(proc.proc.pid, signal.SIGCONT)
        for _ in range(10):  # 0.5 s: caught up by then (70 ms at 1.25x takes 0.28 s)
            test_node.spin_for(0.05)
            take()
    samples.sort()
    worst, first = 0.0, 0
    for last in range(len(samples)):
        while samples[last][0] - samples[first][0] > 0.020:
            first += 1
        worst = max(worst, samples[last][1] - samples[first][1])
    print(f"largest sim-time advance in 20 ms of the sim's wall time: {worst * 1e3:.1f} ms")
    assert worst < 0.020 * 1.25 + 0.010, worst  # a burst: ~0.09 (the 70 ms owed + 20 ms)
