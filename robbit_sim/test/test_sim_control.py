"""sim_node's simulation control over DDS (simulation_interfaces' operations): ~/pause,
~/resume, ~/is_paused, ~/step_simulation, ~/set_robot_state and the latched sim/paused.

The test process plays the controller where one is needed (as in test_sim_node.py): it
answers each hw/motor/feedback sample with a hw/motor/command stamped with the sample's stamp.
"""

import pytest
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Bool
from std_srvs.srv import Trigger
from test_sim_node import RELIABLE, Recorder, command_publishers, stamp_s, start_sim

from robbit_msgs.msg import HwMotorCommand, HwMotorFeedback, RobotState
from robbit_msgs.srv import SetRobotState, StepSimulation
from robbit_sim.physics import RobotParams

pytestmark = pytest.mark.ros
LATCHED = QoSProfile(
    depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)


def ns(clock) -> int:
    return clock.clock.sec * 1_000_000_000 + clock.clock.nanosec


def test_pause_freezes_sim_time_and_resume_goes_on(ros_processes, test_node):
    rec = Recorder(test_node)
    start_sim(ros_processes, pacing='realtime', clock_publish_rate=100.0)
    rec.wait_connected(test_node)
    test_node.spin_until(lambda: rec.clock and ns(rec.clock[-1]) > 300_000_000, 30, '0.3 s')
    paused = test_node.call(Trigger, '/robbit/sim_node/pause')
    assert paused.success and paused.message.startswith('paused at sim time ')
    at = round(float(paused.message.split()[-2]) * 1e9)
    assert at % 1_000_000 == 0  # a period boundary (between /clock ticks of 10 ms)
    feedback_at_pause = len(rec.feedback)
    test_node.spin_for(1.0)
    # /clock ends exactly at the pause, nothing more is published while paused
    assert ns(rec.clock[-1]) == at
    assert len(rec.feedback) == feedback_at_pause
    assert test_node.call(Trigger, '/robbit/sim_node/is_paused').success
    flags = []  # latched: a late subscriber learns the sim is paused
    test_node.node.create_subscription(Bool, 'sim/paused', flags.append, LATCHED)
    test_node.spin_until(lambda: flags, 10, 'sim/paused')
    assert flags[-1].data is True
    resumed = test_node.call(Trigger, '/robbit/sim_node/resume')
    assert resumed.success and resumed.message == f'playing from sim time {at / 1e9:.6f} s'
    test_node.spin_until(lambda: ns(rec.clock[-1]) > at + 200_000_000, 10, 'the clock again')
    assert flags[-1].data is False
    # the feedback stream goes on from the pause without a gap
    stamps = [round(stamp_s(f.header.stamp) * 1e3) for f in rec.feedback]
    resumed_at = stamps.index(at // 1_000_000)
    assert stamps[resumed_at - 1] == at // 1_000_000 - 1
    refused = test_node.call(StepSimulation, '/robbit/sim_node/step_simulation')
    assert not refused.success and 'pause first' in refused.status_message


def test_steps_from_paused_publish_exactly_n_periods_each_answered(ros_processes, test_node):
    """Lockstep: every stepped period waits for the controller's answer to its sample."""
    motor, _servo = command_publishers(test_node)
    clock = []
    test_node.node.create_subscription(Clock, '/clock', clock.append, RELIABLE)
    samples = []

    def answer(msg):
        samples.append(msg)
        command = HwMotorCommand(current_ma=800)
        command.header.stamp = msg.header.stamp
        motor.publish(command)

    test_node.node.create_subscription(
        HwMotorFeedback, 'hw/motor/feedback', answer, qos_profile_sensor_data
    )
    sim = start_sim(ros_processes, pacing='lockstep', lockstep_timeout=5.0)
    test_node.spin_until(lambda: len(samples) > 100, 60, '100 lockstep periods')
    paused = test_node.call(Trigger, '/robbit/sim_node/pause')
    at = round(float(paused.message.split()[-2]) * 1e9)
    assert max(stamp_s(s.header.stamp) for s in samples) * 1e9 < at
    step = StepSimulation.Request(steps=1000)
    done = test_node.call(StepSimulation, '/robbit/sim_node/step_simulation', step, timeout=60)
    assert done.success, done.status_message
    assert done.status_message.endswith(f'-> {(at + 10**9) / 1e9:.6f} s; paused')
    test_node.spin_until(lambda: ns(clock[-1]) == at + 10**9, 10, '/clock at the end')
    test_node.spin_for(0.3)
    assert ns(clock[-1]) == at + 10**9  # exactly 1000 periods, then still
    stepped = sorted(t for t in (round(stamp_s(s.header.stamp) * 1e9) for s in samples) if t >= at)
    assert stepped == [at + k * 1_000_000 for k in range(1000)]  # every sample, once
    sim.stop()
    log = sim.log_path.read_text()
    assert 'lockstep: no hw/motor/command' not in log  # each one answered in time
    assert 'stepped 1000 periods' in log


def test_set_robot_state_puts_the_robot_there_and_refuses_a_buried_foot(ros_processes, test_node):
    rec = Recorder(test_node)
    start_sim(ros_processes, pacing='realtime')
    rec.wait_connected(test_node)
    test_node.spin_until(lambda: rec.state, 30, 'sim/state')
    test_node.call(Trigger, '/robbit/sim_node/pause')
    p = RobotParams()
    state = SetRobotState.Request(x=1.5, y=p.radius - p.eccentricity, flywheel_velocity=30.0)
    done = test_node.call(SetRobotState, '/robbit/sim_node/set_robot_state', state)
    assert done.success, done.status_message
    buried = SetRobotState.Request(x=0.0, y=0.0)
    refused = test_node.call(SetRobotState, '/robbit/sim_node/set_robot_state', buried)
    assert not refused.success and 'below the ground' in refused.status_message
    seen = len(rec.state)
    one = StepSimulation.Request(steps=1)
    assert test_node.call(StepSimulation, '/robbit/sim_node/step_simulation', one).success
    test_node.spin_until(lambda: len(rec.state) > seen, 10, 'the stepped state')
    first: RobotState = rec.state[seen]
    assert first.x == pytest.approx(1.5, abs=1e-3)
    assert first.flywheel_velocity == pytest.approx(30.0, rel=0.05)
