"""Motor-driver logic (robbit_control.motor), plain pytest: conversions against closed forms,
limits with their reasons, NaN rejection, the sim-time watchdog."""

import math

import pytest

from robbit_control.motor import (
    CurrentCommand,
    MotorController,
    MotorLimits,
    MotorModel,
    Watchdog,
    command_for_torque,
    flywheel_torque,
)

MODEL = MotorModel(gear_ratio=2.4, torque_constant=0.0534, counts_per_revolution=2000)
LIMITS = MotorLimits(torque_limit=0.5, current_limit=5.0)


def test_torque_to_current_through_gear_and_torque_constant():
    # 0.16 N·m at the flywheel = 0.0667 N·m at the motor = 1.2484 A.
    command = command_for_torque(0.16, MODEL, LIMITS)
    assert command.current_ma == round(0.16 / (2.4 * 0.0534) * 1000) == 1248
    assert command.torque_applied == pytest.approx(1.248 * 0.0534 * 2.4)
    assert not command.limited and not command.error
    assert MODEL.torque_for_current(MODEL.current_for_torque(-0.2)) == pytest.approx(-0.2)


def test_reversed_motor_flips_current_and_feedback():
    reversed_model = MotorModel(direction=-1)
    assert reversed_model.current_for_torque(0.1) == -MODEL.current_for_torque(0.1)
    assert reversed_model.flywheel_velocity(100) == -MODEL.flywheel_velocity(100)


def test_torque_reference():
    assert flywheel_torque(0.1, 'flywheel') == 0.1
    assert flywheel_torque(0.1, 'motor', 2.4) == pytest.approx(0.24)
    with pytest.raises(ValueError, match='torque_reference'):
        flywheel_torque(0.1, 'wheel')


def test_torque_limit_clamps_with_reason():
    command = command_for_torque(-0.9, MODEL, LIMITS)
    assert command.torque_applied == pytest.approx(-0.5, abs=1e-3)
    assert 'torque limit' in command.limited


def test_current_limit_wins_when_tighter():
    command = command_for_torque(0.5, MODEL, MotorLimits(torque_limit=1.0, current_limit=2.0))
    assert command.current_ma == 2000
    assert 'current limit' in command.limited


@pytest.mark.parametrize('bad', [math.nan, math.inf, -math.inf])
def test_non_finite_setpoints_give_zero_current_and_an_error(bad):
    command = command_for_torque(bad, MODEL, LIMITS)
    assert command == CurrentCommand(0, 0.0, error=command.error)
    assert 'non-finite' in command.error


def test_encoder_conversion_is_flywheel_side():
    # One motor revolution = 2000 counts = 1/2.4 flywheel turn.
    assert MODEL.flywheel_position(2000) == pytest.approx(2 * math.pi / 2.4)
    # 58 rad/s at the flywheel = 58·2.4·60/2π rpm at the motor.
    rpm = 58 * 2.4 * 60 / (2 * math.pi)
    assert MODEL.flywheel_velocity(rpm) == pytest.approx(58.0)


def test_model_validation():
    with pytest.raises(ValueError, match='gear_ratio'):
        MotorModel(gear_ratio=0.0)
    with pytest.raises(ValueError, match='direction'):
        MotorModel(direction=0)


def test_watchdog_trips_once_past_its_timeout_and_recovers():
    dog = Watchdog(0.05)
    assert not dog.check(10.0)  # not armed before the first setpoint
    dog.feed(1.0)
    assert not dog.check(1.05)
    assert dog.check(1.0501) and dog.tripped
    assert not dog.check(1.2)  # once
    assert dog.feed(1.3) and not dog.tripped
    dog.check(0.5)  # sim clock went back: restart the interval
    assert not dog.check(0.54) and dog.check(0.56)


def test_controller_watchdog_and_nan():
    ctl = MotorController(MODEL, LIMITS, watchdog_timeout=0.05)
    assert not ctl.enabled
    assert ctl.on_setpoint(0.0, 0.16).current_ma == 1248 and ctl.enabled
    assert ctl.on_tick(0.04) is None
    tripped = ctl.on_tick(0.051)
    assert tripped.current_ma == 0 and ctl.watchdog_tripped and 'watchdog' in ctl.fault
    assert ctl.on_tick(0.06) is None
    ctl.on_setpoint(0.07, 0.1)
    assert not ctl.watchdog_tripped and ctl.enabled and ctl.fault == ''
    nan = ctl.on_setpoint(0.08, math.nan)
    assert nan.current_ma == 0 and not ctl.enabled and 'non-finite' in ctl.fault
    assert ctl.torque_setpoint == 0.1  # last valid setpoint is kept for motor/state
    # NaN does not feed the watchdog: 0.07 + 0.05 is the deadline.
    assert ctl.on_tick(0.121) is not None


def test_stall_watch_trips_once_on_a_value_that_stops_moving_in_wall_time():
    from robbit_control.motor import StallWatch

    watch = StallWatch(0.5)
    assert not watch.check(None, 0.0) and not watch.check(0.0, 0.1)  # held at t = 0: not armed
    assert not watch.check(0.0, 5.0)
    assert not watch.check(1.0, 5.0)  # the sim time moved: armed
    assert not watch.check(1.0, 5.5)
    assert watch.check(1.0, 5.51) and watch.tripped  # 0.51 s of wall time on the same value
    assert not watch.check(1.0, 9.0)  # once
    assert not watch.check(1.2, 9.1) and not watch.tripped  # moves again: re-armed
    off = StallWatch(0.0)
    assert not off.check(1.0, 0.0) and not off.check(1.0, 100.0)  # 0: off (lockstep)
