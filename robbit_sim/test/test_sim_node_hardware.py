"""SimulatedHardware (the sim_node's physics + device loop, no ROS API): periods, commands."""

import math

import pytest

from robbit_sim.hardware import build_hardware
from robbit_sim.sim_params import SIM_SPECS, defaults


def hardware(**changes):
    return build_hardware({**defaults(SIM_SPECS), **changes})


def test_one_feedback_sample_per_period():
    hw = hardware()
    assert hw.steps_per_period == 5
    for k in range(1, 30):
        hw.advance()
        assert hw.epos2.samples_taken == k
        assert hw.time_ns == k * 1_000_000


def test_current_is_clamped_and_non_finite_values_ignored():
    hw = hardware()
    assert 'clamped' in hw.command_current(1e9)
    assert hw.epos2.setpoint_ma == 5000.0
    assert 'ignored' in hw.command_current(math.nan)
    assert hw.epos2.setpoint_ma == 5000.0
    assert hw.command_current(-1200) == ''
    assert hw.epos2.setpoint_ma == -1200.0


def test_pulses_outside_the_servo_range_are_ignored():
    hw = hardware()
    for pulse in (0, 999, 2001, 65535):
        assert 'ignored' in hw.command_pulse(pulse)
    assert hw.servo.pulse_us == hw.servo.release_pulse_us


@pytest.mark.parametrize('brake_model', ['ideal', 'servo'])
def test_engage_pulse_locks_the_flywheel_after_the_plate_travel(brake_model):
    hw = hardware(**{'physics.brake_model': brake_model})
    hw.command_current(3000)
    for _ in range(100):
        hw.advance()
    hw.state()
    assert hw.command_pulse(1600) == ''
    locked_at = None
    for k in range(200):
        hw.advance()
        if hw.state().brake_locked:
            locked_at = k + 1
            break
    # frame wait (<= 20 ms) + travel (57 ms) [+ the next pin for 'servo']
    assert locked_at is not None and 57 <= locked_at <= 200


def test_reset_returns_to_rest_and_keeps_the_time():
    hw = hardware()
    hw.command_current(4000)
    for _ in range(200):
        hw.advance()
    assert hw.state().flywheel_velocity > 1.0
    hw.reset()
    s = hw.state()
    assert (s.x, s.phi, s.x_dot, s.flywheel_velocity, s.energy) == (0.0, 0.0, 0.0, 0.0, 0.0)
    assert hw.time_ns == 200 * 1_000_000
    assert hw.feedback()[2] == 0  # EPOS2 at zero current
    hw.advance()
    assert hw.state().x == pytest.approx(0.0, abs=1e-12)


def test_two_runs_are_identical():
    def run():
        hw = hardware()
        out = []
        for k in range(300):
            hw.command_current(2500 if k < 150 else -1000)
            if k == 100:
                hw.command_pulse(1600)
            hw.advance()
            out.append((hw.feedback(), hw.state()))
        return out

    assert run() == run()
