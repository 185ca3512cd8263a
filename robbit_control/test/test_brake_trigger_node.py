"""brake_trigger as its own process over DDS, driven by a synthetic encoder from this test.

Sim time: the node runs with use_sim_time true and this test is the clock. It publishes /clock
and one encoder sample per 1 ms step, then waits for the torque setpoint that answers that
sample (the node stamps every output with its sample's stamp) before the next step: a
lockstep loop, so the result does not depend on the machine's speed. Encoder samples are
best effort; a step whose answer does not come is re-sent.
"""

from __future__ import annotations

import pytest
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.qos import qos_profile_sensor_data
from rosgraph_msgs.msg import Clock
from std_srvs.srv import SetBool

from robbit_common.polled import SAMPLE_READER_QOS
from robbit_common.qos import contract_qos
from robbit_common.testing import NS_ARGS, seconds, to_time
from robbit_msgs.msg import BrakeCommand, BrakeEvent, EncoderState, HwServoCommand, MotorCommand

pytestmark = pytest.mark.ros

DT = 1e-3
T0 = 100.0  # sim time of the first sample [s]
I_S, I_R = 3e-3, 1.5e-3
GAIN = I_S * I_R / (I_S + I_R)  # eqs 8-9, computed here independently of the node
TORQUE, LIMIT, HOLD, RELEASE = 0.16, 0.058, 0.1, 0.08
ENGAGE_US, RELEASE_US = 1600, 1500


class Rig:
    """The test's side of the graph: clock + encoder out, every brake_trigger output in."""

    def __init__(self, test_node):
        self.tn = test_node
        node = test_node.node
        self.clock = node.create_publisher(Clock, '/clock', 1)
        self.encoder = node.create_publisher(EncoderState, 'encoder', qos_profile_sensor_data)
        self.setpoints: dict[float, float] = {}  # sample time -> torque
        self.setpoint_log: list[tuple[float, float]] = []
        self.brakes: list[tuple[float, bool]] = []
        self.servo: list[tuple[float, int]] = []
        self.events: list[BrakeEvent] = []
        self.subs = [
            node.create_subscription(
                MotorCommand,
                'motor/torque_setpoint',
                self._setpoint,
                contract_qos('motor/torque_setpoint', 10),
            ),
            node.create_subscription(
                BrakeCommand, 'brake/command', self._brake, contract_qos('brake/command', 10)
            ),
            node.create_subscription(
                HwServoCommand,
                'hw/servo/command',
                self._servo,
                contract_qos('hw/servo/command', 10),
            ),
            node.create_subscription(
                BrakeEvent,
                'brake/events',
                self.events.append,
                contract_qos('brake/events', 100),
            ),
        ]
        self.enable = node.create_client(SetBool, 'brake_trigger/enable')
        self.set_params = node.create_client(SetParameters, 'brake_trigger/set_parameters')

    def _setpoint(self, msg):
        t = round(seconds(msg.header.stamp), 6)
        self.setpoints[t] = msg.torque
        self.setpoint_log.append((t, msg.torque))

    def _brake(self, msg):
        self.brakes.append((round(seconds(msg.header.stamp), 6), msg.engage))

    def _servo(self, msg):
        self.servo.append((round(seconds(msg.header.stamp), 6), msg.pulse_us))

    def connect(self):
        self.tn.wait_for_subscribers(self.encoder)
        self.tn.wait_for_subscribers(self.clock)
        for sub in self.subs:
            self.tn.wait_for_publishers(sub)
        self.tn.spin_until(self.enable.service_is_ready, what='~/enable service')

    def tick(self, t: float):
        self.clock.publish(Clock(clock=to_time(t)))

    def step(self, t: float, omega: float) -> float:
        """Clock to t, one encoder sample (ω_rel), wait for its setpoint; returns the torque."""
        msg = EncoderState()
        msg.header.stamp = to_time(t)
        msg.velocity = omega
        return self.tn.lockstep_sample(
            self.clock, self.encoder, msg, t, self.setpoints, 'torque setpoint'
        )

    def call(self, client, request):
        future = client.call_async(request)
        self.tn.spin_until(future.done, what=f'{client.srv_name} response')
        return future.result()


def start(ros_processes, **params):
    # a setpoint for every sample (the lockstep contract): the rig steps sample by sample; the
    # torques of these tests are flywheel-side; the rig's clock waits on the test (lockstep):
    # wall-time staleness off unless asked for
    params = {
        'use_sim_time': True,
        'setpoint_heartbeat': 0.0,
        'torque_reference': 'flywheel',
        'encoder_wall_timeout': 0.0,
        **params,
    }
    return ros_processes('robbit_control', 'brake_trigger', NS_ARGS, params=params)


def test_cycle_brakes_within_one_sample_and_holds_torque_off(ros_processes, test_node):
    proc = start(ros_processes, trigger='plain')
    rig = Rig(test_node)
    rig.connect()
    slope = 0.7  # rad/s per sample: dζ_lim is crossed between samples, not on one
    k_lim = next(k for k in range(1000) if GAIN * slope * k >= LIMIT)
    assert GAIN * slope * k_lim - LIMIT > 1e-6  # not a boundary case
    for k in range(k_lim):
        assert rig.step(T0 + k * DT, slope * k) == pytest.approx(TORQUE), f'sample {k}'
    t_lock = T0 + k_lim * DT
    omega_lock = slope * k_lim
    assert rig.step(t_lock, omega_lock) == 0.0
    test_node.spin_until(lambda: rig.events and rig.servo and rig.brakes, what='brake outputs')
    # The brake answers the very sample at which dζ reached the limit.
    assert rig.servo[0] == (round(t_lock, 6), ENGAGE_US)
    assert rig.brakes[0] == (round(t_lock, 6), True)
    event = rig.events[0]
    assert event.hop == 1
    assert seconds(event.header.stamp) == pytest.approx(t_lock)
    assert event.relative_speed == pytest.approx(omega_lock)
    assert event.impulse == pytest.approx(GAIN * omega_lock)
    assert event.torque == pytest.approx(TORQUE)
    # From the first sample the cycle charged on; on a loaded host the node may take up the
    # charge one sample late (its sim clock starting after the first sample), never more.
    assert k_lim * DT - DT - 1e-9 <= event.stance_time <= k_lim * DT + 1e-9
    # HOLD: torque 0 for the hold time (flywheel locked: ω_rel 0), brake released at its delay.
    hold_steps = round(HOLD / DT)
    torques = [rig.step(t_lock + j * DT, 0.0) for j in range(1, hold_steps + 3)]
    assert all(tq == 0.0 for tq in torques[: hold_steps - 1])
    assert torques[-1] == pytest.approx(TORQUE)
    back = next(j for j, tq in enumerate(torques, start=1) if tq > 0)
    assert back * DT == pytest.approx(HOLD, abs=DT)
    test_node.spin_until(lambda: len(rig.brakes) >= 2 and len(rig.servo) >= 2, what='release')
    t_release, engage = rig.brakes[1]
    assert not engage and t_release - t_lock == pytest.approx(RELEASE, abs=DT)
    assert rig.servo[1] == (t_release, RELEASE_US)
    assert len(rig.events) == 1
    assert proc.alive(), proc.output()


def test_compensated_trigger_brakes_ahead_of_the_torque_cut(ros_processes, test_node):
    proc = start(ros_processes)  # trigger: compensated, the default
    rig = Rig(test_node)
    rig.connect()
    omega, k = 0.0, 0
    while not rig.events and k < 1000:  # a plant that follows the setpoints (no delays)
        torque = rig.step(T0 + k * DT, omega)
        assert 0.0 <= torque <= TORQUE + 1e-12
        omega += torque / I_R * DT
        k += 1
    test_node.spin_until(lambda: rig.events and rig.servo and rig.brakes, what='brake outputs')
    t_brake, pulse = rig.servo[0]
    assert pulse == ENGAGE_US and rig.brakes[0] == (t_brake, True)
    assert rig.setpoints[t_brake] == pytest.approx(TORQUE)  # the torque stays on
    event = rig.events[0]
    t_cut = round(seconds(event.header.stamp), 6)
    # the brake went out a frame wait and the plate travel ahead of the lock the torque cut
    # aims at: at least the travel ahead of the cut
    assert t_cut - t_brake > 0.057
    assert rig.setpoints[t_cut] == 0.0
    assert event.impulse == pytest.approx(LIMIT, rel=0.02)  # predicted at the lock
    assert GAIN * omega == pytest.approx(LIMIT, rel=0.03)
    assert len(rig.events) == 1 and len(rig.brakes) == 1
    assert proc.alive(), proc.output()


def test_disable_stops_the_cycle_and_enable_restarts_it(ros_processes, test_node):
    proc = start(ros_processes)
    rig = Rig(test_node)
    rig.connect()
    assert rig.step(T0, 0.0) == pytest.approx(TORQUE)
    reply = rig.call(rig.enable, SetBool.Request(data=False))
    assert reply.success and 'disabled by ~/enable at t=100.000 s' in reply.message
    assert reply.message in proc.output()  # logged, with the sim time and who asked
    for k in range(1, 20):  # far above the trigger speed: nothing fires while disabled
        assert rig.step(T0 + k * DT, 200.0) == 0.0
    assert not rig.events and not any(engage for _, engage in rig.brakes)
    assert rig.call(rig.enable, SetBool.Request(data=True)).success
    assert rig.step(T0 + 20 * DT, 1.0) == pytest.approx(TORQUE)
    rig.step(T0 + 21 * DT, 200.0)
    test_node.spin_until(lambda: rig.events, what='a brake after re-enabling')


def test_enabled_parameter_stops_and_restarts_the_cycle(ros_processes, test_node):
    proc = start(ros_processes)
    rig = Rig(test_node)
    rig.connect()
    assert rig.step(T0, 0.0) == pytest.approx(TORQUE)
    assert set_param(rig, 'enabled', False).successful
    assert rig.step(T0 + DT, 1.0) == 0.0
    assert 'cycle disabled by parameter enabled' in proc.output()
    assert set_param(rig, 'enabled', True).successful
    assert rig.step(T0 + 2 * DT, 1.0) == pytest.approx(TORQUE)
    assert 'cycle enabled by parameter enabled' in proc.output()


def test_stale_encoder_gives_torque_zero_until_samples_return(ros_processes, test_node):
    start(ros_processes, encoder_timeout=0.02)
    rig = Rig(test_node)
    rig.connect()
    for k in range(5):
        assert rig.step(T0 + k * DT, 1.0) == pytest.approx(TORQUE)
    # The clock runs on, the encoder is silent: within the timeout (+ one check period) the
    # node commands torque 0 by itself.
    t = T0 + 4 * DT
    n_before = len(rig.setpoint_log)
    while not any(tq == 0.0 for _, tq in rig.setpoint_log[n_before:]):
        t += DT
        assert t < T0 + 0.2, 'no torque 0 after the encoder went silent'
        rig.tick(t)
        test_node.spin_for(0.002)
    t_zero = next(ts for ts, tq in rig.setpoint_log[n_before:] if tq == 0.0)
    assert 0.02 < t_zero - (T0 + 4 * DT) <= 0.02 + 0.005 + 2 * DT
    assert not any(engage for _, engage in rig.brakes)  # safe state: released
    assert rig.step(t + DT, 1.0) == pytest.approx(TORQUE)  # samples are back


def set_param(rig, name, value):
    if isinstance(value, bool):
        pv = ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=value)
    elif isinstance(value, float):
        pv = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value)
    else:
        pv = ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=value)
    request = SetParameters.Request(parameters=[Parameter(name=name, value=pv)])
    return rig.call(rig.set_params, request).results[0]


def test_set_parameters_rejects_impossible_combinations_with_a_reason(ros_processes, test_node):
    start(ros_processes)
    rig = Rig(test_node)
    rig.connect()
    result = set_param(rig, 'release_delay', 0.2)
    assert not result.successful and 'hold_time' in result.reason
    result = set_param(rig, 'impulse_limit', 0.5)  # 500 rad/s: beyond the motor's speed
    assert not result.successful and 'never fire' in result.reason
    result = set_param(rig, 'servo_engage_us', 1510)
    assert not result.successful and 'apart' in result.reason
    result = set_param(rig, 'hold_time', 20.0)  # outside the declared range
    assert not result.successful
    assert set_param(rig, 'torque', 0.2).successful
    assert rig.step(T0, 0.0) == pytest.approx(0.2)
    # an integer for a double parameter, as `ros2 param set ... torque 0` sends it
    assert set_param(rig, 'torque', 0).successful
    assert rig.step(T0 + DT, 0.0) == 0.0


def test_bad_start_up_values_stop_the_node_with_the_reason(ros_processes):
    proc = start(ros_processes, hold_time=0.05, release_delay=0.08)
    assert proc.proc.wait(30) != 0
    assert 'brake still locks' in proc.output()


def test_setpoints_go_out_on_change_and_with_the_heartbeat(ros_processes, test_node):
    """setpoint_heartbeat 0.02: a steady torque goes out every 20 ms, a change at once."""
    start(ros_processes, setpoint_heartbeat=0.02)
    rig = Rig(test_node)
    # a burst of 61 samples: a writer history that holds them all (best effort, as the driver)
    rig.encoder = test_node.node.create_publisher(EncoderState, 'encoder', SAMPLE_READER_QOS)
    rig.connect()
    # charging at a speed far below the limit: the same torque at every sample (the first
    # one through the rig's retries, so the best-effort path is up before the burst)
    assert rig.step(T0, 1.0) == pytest.approx(TORQUE)
    for k in range(1, 61):
        rig.tick(T0 + k * DT)
        msg = EncoderState()
        msg.header.stamp = to_time(T0 + k * DT)
        msg.velocity = 1.0
        rig.encoder.publish(msg)
    test_node.spin_until(
        lambda: round(T0 + 60 * DT, 6) in rig.setpoints, what='the 60 ms heartbeat'
    )
    sent = sorted(rig.setpoints)
    # the first sample, then every 20 ms of sample time: 0, 20, 40, 60 ms
    assert sent == [round(T0 + k * DT, 6) for k in (0, 20, 40, 60)], sent
    assert all(rig.setpoints[t] == pytest.approx(TORQUE) for t in sent)
    # a change goes out with the sample that caused it: the brake fires at 200 rad/s
    t_fire = T0 + 61 * DT
    rig.tick(t_fire)
    msg = EncoderState()
    msg.header.stamp = to_time(t_fire)
    msg.velocity = 200.0
    rig.encoder.publish(msg)
    test_node.spin_until(lambda: round(t_fire, 6) in rig.setpoints, what='the changed setpoint')
    assert rig.setpoints[round(t_fire, 6)] == 0.0
