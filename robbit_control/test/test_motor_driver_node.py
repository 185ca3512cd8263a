"""motor_driver as its own process over DDS: device units, limits, NaN, watchdog, shutdown.

Sim time: the node runs with use_sim_time true and this test publishes /clock. Each 1 ms step
publishes the clock and one hw/motor/feedback sample, and waits for the encoder sample the node
makes of it (same stamp), so the node has seen that step before the test goes on.
"""

from __future__ import annotations

import math

import pytest
from rclpy.qos import qos_profile_sensor_data
from rosgraph_msgs.msg import Clock

from robbit_common.qos import contract_qos
from robbit_common.testing import NS_ARGS, seconds, to_time
from robbit_msgs.msg import EncoderState, HwMotorCommand, HwMotorFeedback, MotorCommand, MotorState

pytestmark = pytest.mark.ros

DT = 1e-3
T0 = 50.0
GEAR, KT, CPR = 2.4, 0.0534, 2000


class Rig:
    def __init__(self, test_node):
        self.tn = test_node
        node = test_node.node
        self.clock = node.create_publisher(Clock, '/clock', 1)
        self.feedback = node.create_publisher(
            HwMotorFeedback, 'hw/motor/feedback', qos_profile_sensor_data
        )
        self.setpoint = node.create_publisher(
            MotorCommand, 'motor/torque_setpoint', contract_qos('motor/torque_setpoint', 10)
        )
        self.commands: list[tuple[float, int]] = []
        self.encoders: dict[float, EncoderState] = {}
        self.states: list[MotorState] = []
        self.subs = [
            node.create_subscription(
                HwMotorCommand,
                'hw/motor/command',
                lambda m: self.commands.append((seconds(m.header.stamp), m.current_ma)),
                contract_qos('hw/motor/command', 10),
            ),
            node.create_subscription(
                EncoderState,
                'encoder',
                lambda m: self.encoders.__setitem__(round(seconds(m.header.stamp), 6), m),
                qos_profile_sensor_data,
            ),
            node.create_subscription(MotorState, 'motor/state', self.states.append, 10),
        ]
        self.t = T0

    def connect(self):
        for pub in (self.clock, self.feedback, self.setpoint):
            self.tn.wait_for_subscribers(pub)
        for sub in self.subs:
            self.tn.wait_for_publishers(sub)

    def step(self, counts=0, rpm=0, current_ma=0, statusword=0x0137):
        """Advance the clock one DT with one feedback sample; returns its encoder sample."""
        self.t += DT
        msg = HwMotorFeedback()
        msg.header.stamp = to_time(self.t)
        msg.position_counts, msg.velocity_rpm = counts, rpm
        msg.current_ma, msg.statusword = current_ma, statusword
        return self.tn.lockstep_sample(
            self.clock, self.feedback, msg, self.t, self.encoders, 'encoder sample'
        )

    def send(self, torque):
        """A setpoint at the current sim time; returns the hw command it produced."""
        n = len(self.commands)
        msg = MotorCommand()
        msg.header.stamp = to_time(self.t)
        msg.torque = torque
        self.setpoint.publish(msg)
        self.tn.spin_until(lambda: len(self.commands) > n, what=f'hw command for {torque}')
        return self.commands[-1][1]

    def state(self, **feedback):
        """The next motor/state (100 Hz sim time: steps the clock until one comes)."""
        n = len(self.states)
        while len(self.states) == n:
            self.step(**feedback)
        return self.states[-1]


def start_rig(ros_processes, test_node, command_heartbeat):
    """motor_driver on sim time with ``command_heartbeat`` [s], connected, one step taken."""
    rig = Rig(test_node)
    rig.proc = ros_processes(
        'robbit_control',
        'motor_driver',
        NS_ARGS,
        # the rig's clock is a lockstep one (it waits on the test): wall watchdog off
        params={
            'use_sim_time': True,
            'command_heartbeat': command_heartbeat,
            'torque_reference': 'flywheel',
            'watchdog_wall_timeout': 0.0,
        },
    )
    rig.connect()
    rig.step()
    return rig


@pytest.fixture
def rig(ros_processes, test_node):
    # a hw command for every setpoint (the lockstep contract): the rig counts them one by one
    return start_rig(ros_processes, test_node, command_heartbeat=0.0)


def test_current_goes_out_on_change_and_with_the_heartbeat(ros_processes, test_node):
    """command_heartbeat 0.02: a steady current every 20 ms of setpoint time, a change at once."""
    rig = start_rig(ros_processes, test_node, command_heartbeat=0.02)
    start = rig.t
    assert rig.send(0.16) == 1248  # the first (waited for: the reliable path is up)
    for k in range(5, 41, 5):  # one setpoint per 5 ms (8: within the reader's depth)
        msg = MotorCommand()
        msg.header.stamp = to_time(start + k * DT)
        msg.torque = 0.16
        rig.setpoint.publish(msg)
    last = round(start + 40 * DT, 6)
    test_node.spin_until(
        lambda: any(round(t, 6) == last for t, _ in rig.commands), what='the 40 ms heartbeat'
    )
    stamps = [round(t, 6) for t, _ in rig.commands]
    assert stamps == [round(start + k * DT, 6) for k in (0, 20, 40)], stamps
    assert all(current == 1248 for _, current in rig.commands)
    msg = MotorCommand()
    msg.header.stamp = to_time(start + 41 * DT)
    msg.torque = 0.0  # a change: out at once
    rig.setpoint.publish(msg)
    test_node.spin_until(lambda: rig.commands[-1][1] == 0, what='the changed current')
    assert round(rig.commands[-1][0], 6) == round(start + 41 * DT, 6)


def test_device_units_for_a_known_torque_and_encoder_in_si(rig):
    assert rig.send(0.16) == round(0.16 / (GEAR * KT) * 1000) == 1248
    assert rig.send(-0.1) == round(-0.1 / (GEAR * KT) * 1000)
    rpm = 1330  # motor side
    encoder = rig.step(counts=3 * CPR, rpm=rpm, current_ma=780)
    assert encoder.counts == 3 * CPR
    assert encoder.position == pytest.approx(3 * 2 * math.pi / GEAR)
    assert encoder.velocity == pytest.approx(rpm * 2 * math.pi / 60 / GEAR)
    state = rig.state(current_ma=780)
    assert state.current == pytest.approx(0.78)
    assert state.enabled and not state.watchdog_tripped and state.fault == ''
    assert state.torque_setpoint == pytest.approx(-0.1)
    assert state.cycle_rate > 0.0


def test_setpoints_above_the_limit_are_clamped(rig):
    limit_ma = round(0.5 / (GEAR * KT) * 1000)  # default torque_limit 0.5 N*m
    assert rig.send(2.0) == limit_ma
    assert rig.send(-2.0) == -limit_ma
    state = rig.state()
    assert state.torque_applied == pytest.approx(-0.5, abs=1e-3)
    assert state.torque_setpoint == -2.0
    assert 'torque limit' in state.fault


def test_nan_is_rejected_with_zero_current_and_an_error(rig):
    assert rig.send(0.16) == 1248
    assert rig.send(math.nan) == 0
    state = rig.state()
    assert not state.enabled and 'non-finite' in state.fault
    assert rig.send(math.inf) == 0
    assert rig.send(0.16) == 1248
    assert rig.state().fault == ''


def test_watchdog_trips_at_its_timeout_and_recovers(rig):
    t_set = rig.t
    assert rig.send(0.16) == 1248
    n = len(rig.commands)
    while len(rig.commands) == n:
        rig.step()
        assert rig.t < t_set + 0.2, 'watchdog did not trip'
    t_trip, current = rig.commands[-1]
    assert current == 0
    # Timeout 50 ms; checked every 5 ms of sim time (+ one clock step of delivery slack).
    assert 0.05 < t_trip - t_set <= 0.05 + 0.005 + 2 * DT
    state = rig.state()
    assert state.watchdog_tripped and not state.enabled and 'watchdog' in state.fault
    assert rig.send(0.1) == round(0.1 / (GEAR * KT) * 1000)
    state = rig.state()
    assert not state.watchdog_tripped and state.enabled
    assert rig.proc.output().count('watchdog: no torque setpoint') == 1  # one log line


def test_zero_current_on_shutdown(rig):
    assert rig.send(0.16) == 1248
    assert rig.proc.stop() == 0
    rig.tn.spin_until(lambda: rig.commands[-1][1] == 0, what='zero current after SIGINT')


def test_wall_watchdog_zeroes_the_current_when_the_clock_stops(ros_processes, test_node):
    """Issue 13 item 7: the sim-time watchdog cannot fire on a stopped clock; the wall-time one
    zeroes the current within its timeout (+ one 0.1 s check), says why, and recovers when the
    clock moves again."""
    import time

    rig = Rig(test_node)
    rig.proc = ros_processes(
        'robbit_control',
        'motor_driver',
        NS_ARGS,
        params={'use_sim_time': True, 'command_heartbeat': 0.0, 'watchdog_wall_timeout': 0.3},
    )
    rig.connect()
    rig.step()
    assert rig.send(0.16) == 1248
    stopped = time.monotonic()
    test_node.spin_until(lambda: rig.commands[-1][1] == 0, timeout=3.0, what='zero current')
    assert time.monotonic() - stopped >= 0.3
    assert 'wall-time watchdog: the sim clock stopped' in rig.proc.output()
    n = len(rig.commands)
    msg = MotorCommand()
    msg.header.stamp = to_time(rig.t)
    msg.torque = 0.16
    rig.setpoint.publish(msg)  # a setpoint on the same stopped clock: zero current holds
    test_node.spin_for(0.3)
    assert all(current == 0 for _, current in rig.commands[n:])
    rig.step()
    assert rig.send(0.16) == 1248  # the clock moved: setpoints count again
    assert 'the sim clock moves again' in rig.proc.output()
