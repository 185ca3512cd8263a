"""Device models: EPOS2 current loop and encoder, servo plate timing."""

import math

from hypothesis import given, settings
from hypothesis import strategies as st
import pytest

from robbit_sim.devices import (
    STATUSWORD_OPERATION_ENABLED,
    Epos2Model,
    ServoModel,
    encoder_counts,
    flywheel_velocity,
    motor_rpm,
)

DT = 2e-4  # physics step


def run_constant_speed(epos, theta0, theta_dot, seconds):
    theta = theta0
    for _ in range(round(seconds / DT)):
        epos.update(DT, theta, theta_dot)
        theta += DT * theta_dot
    return theta


@settings(max_examples=100, deadline=None)
@given(theta=st.floats(-500.0, 500.0), cpr=st.sampled_from([42, 500, 2000, 4096]))
def test_encoder_counts_are_whole_counts_below_the_true_angle(theta, cpr):
    counts = encoder_counts(theta, cpr, 2.4)
    motor_turns = theta * 2.4 / (2 * math.pi)
    assert isinstance(counts, int)
    assert counts <= motor_turns * cpr < counts + 1 + 1e-9


def test_rpm_conversion_round_trip():
    for w in (-120.0, -1.0, 0.0, 58.0, 187.0):
        assert flywheel_velocity(motor_rpm(w, 2.4), 2.4) == pytest.approx(w, abs=1e-12)
    # 58 rad/s at the flywheel is 2.4 · 58 · 60 / 2π rpm at the motor
    assert motor_rpm(58.0) == pytest.approx(1329.2, abs=0.1)


@pytest.mark.parametrize('theta_dot', [58.0, -20.0, 3.0])
def test_sampled_velocity_and_position_match_the_motion_within_quantisation(theta_dot):
    epos = Epos2Model(counts_per_revolution=2000, velocity_window=5e-3)
    theta = run_constant_speed(epos, 0.3, theta_dot, 0.1)
    counts, rpm, current, status = epos.sample()
    assert epos.samples_taken == 100  # one per ms
    true_rpm = motor_rpm(theta_dot, 2.4)
    # count difference over the window: ±1 count of quantisation, plus ½ rpm of rounding
    resolution_rpm = 60.0 / (2000 * 5e-3)
    assert abs(rpm - true_rpm) <= resolution_rpm + 0.5
    back = flywheel_velocity(rpm, 2.4)
    assert back == pytest.approx(theta_dot, abs=flywheel_velocity(resolution_rpm + 0.5, 2.4))
    # the position was latched at the last ms instant; within one physics step of θ
    assert (
        abs(counts - encoder_counts(theta, 2000, 2.4))
        <= abs(theta_dot) * DT * 2.4 * 2000 / (2 * math.pi) + 1
    )
    assert current == 0 and status == STATUSWORD_OPERATION_ENABLED == 0x0137


def test_feedback_is_latched_every_millisecond_only():
    epos = Epos2Model()
    seen = set()
    for _ in range(4):  # 0.8 ms: no sample yet
        epos.update(DT, 1.0, 0.0)
    assert epos.samples_taken == 0
    for k in range(5 * 10):
        epos.update(DT, 1.0 + k, 0.0)
        seen.add(epos.sample()[0])
    assert epos.samples_taken == 10
    assert len(seen) == 10


def test_current_is_clamped_to_the_limit_and_torque_follows_kt_and_gear():
    epos = Epos2Model(current_limit_ma=3000.0, current_time_constant=0.5e-3)
    epos.command(10_000)
    assert epos.setpoint_ma == 3000.0
    for _ in range(100):  # 20 ms ≫ 0.5 ms time constant
        torque = epos.update(DT, 0.0, 0.0)
    assert epos.current_ma == pytest.approx(3000.0, rel=1e-9)
    assert torque == pytest.approx(3.0 * 0.0534 * 2.4, rel=1e-9)
    epos.command(-10_000)
    assert epos.setpoint_ma == -3000.0


def test_current_loop_is_first_order_with_its_time_constant():
    epos = Epos2Model(current_time_constant=1e-3)
    epos.command(1000)
    for _ in range(5):  # exactly one time constant
        epos.update(DT, 0.0, 0.0)
    assert epos.current_ma == pytest.approx(1000 * (1 - math.exp(-1)), rel=1e-12)


def test_slew_rate_limit_and_disable():
    epos = Epos2Model(current_time_constant=0.0, current_slew_rate=1e6)  # 1 A per ms
    epos.command(2000)
    epos.update(1e-3, 0.0, 0.0)
    assert epos.current_ma == pytest.approx(1000.0)
    epos.enable(False)
    for _ in range(10):
        assert epos.update(1e-3, 0.0, 0.0) >= 0.0
    assert epos.current_ma == 0.0 and epos.statusword == 0x0140


def test_speed_limit_stops_driving_further():
    epos = Epos2Model(current_time_constant=0.0, max_speed_rpm=1000.0)
    epos.command(2000)
    fast = flywheel_velocity(1100.0)
    assert epos.update(DT, 0.0, fast) == 0.0  # would speed it up further
    epos.command(-2000)
    assert epos.update(DT, 0.0, fast) < 0.0  # braking is allowed


def test_invalid_epos_parameters_are_named():
    with pytest.raises(ValueError, match='torque_constant'):
        Epos2Model(torque_constant=0.0)
    with pytest.raises(ValueError, match='counts_per_revolution'):
        Epos2Model(counts_per_revolution=0)


# -- servo ----------------------------------------------------------------------------------------


def test_servo_engages_after_frame_wait_plus_travel_and_releases_after_travel():
    servo = ServoModel(frame_period=0.02)
    assert servo.travel_time == pytest.approx(18.0 / (60.0 / 0.19))
    for _ in range(round(0.005 / DT)):  # command arrives 5 ms into a 20 ms frame
        servo.update(DT)
    servo.command(servo.engage_pulse_us)
    t_engage = None
    for k in range(round(0.5 / DT)):
        servo.update(DT)
        if servo.engaged:
            t_engage = (k + 1) * DT
            break
    # it waits 15 ms for the next frame, then turns for the travel time
    assert t_engage == pytest.approx(0.015 + servo.travel_time, abs=DT)
    assert servo.blocking
    servo.command(servo.release_pulse_us)
    steps = 0
    while not servo.released:
        servo.update(DT)
        steps += 1
        if not servo.released:
            assert servo.blocking  # the plate blocks the pins until fully open
    assert not servo.blocking
    frame_wait = 0.02 - (t_engage + 0.005) % 0.02
    assert steps * DT == pytest.approx(frame_wait + servo.travel_time, abs=2 * DT)


def test_servo_clamps_pulses_to_its_valid_range():
    servo = ServoModel(frame_period=0.0)
    servo.command(5000)
    assert servo.pulse_us == servo.pulse_max_us == 2000.0
    for _ in range(round(1.0 / DT)):
        servo.update(DT)
    assert servo.angle == pytest.approx(180.0)
    servo.command(0)
    assert servo.pulse_us == 1000.0
    assert servo.pulse_to_angle(-3) == 0.0


def test_servo_rejects_inconsistent_pulses():
    with pytest.raises(ValueError):
        ServoModel(release_pulse_us=1500, engage_pulse_us=1500)
    with pytest.raises(ValueError):
        ServoModel(engage_pulse_us=2500)


def test_sample_clock_does_not_slip_over_long_runs():
    epos = Epos2Model()
    for _ in range(200_000):  # 40 s of 0.2 ms steps
        epos.update(DT, 0.0, 0.0)
    assert epos.samples_taken == 40_000
    assert epos.time == pytest.approx(40.0, abs=1e-9)
