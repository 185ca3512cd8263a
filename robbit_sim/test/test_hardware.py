"""SimulatedHardware: the compiled period (backend 'numba') equals the reference loop ('numpy').

The reference is the Python loop over `Simulator.step` (numpy) with the Epos2Model and ServoModel
classes; the compiled period runs the same per-step sequence in one numba call. Both must give
the same EPOS2 feedback samples (integers: exactly) and the same states (to round-off) over runs
with several hops, brake engage and release, for both brake models.
"""

import math

from hypothesis import given, settings
from hypothesis import strategies as st
import pytest

from robbit_sim.hardware import build_hardware
from robbit_sim.sim_params import SIM_SPECS, defaults

FIELDS = (
    'x',
    'y',
    'phi',
    'x_dot',
    'y_dot',
    'phi_dot',
    'flywheel_angle',
    'flywheel_velocity',
    'normal_impulse',
    'tangential_impulse',
    'energy',
)


def pair(**changes):
    values = {**defaults(SIM_SPECS), **changes}
    return build_hardware(values, backend='numpy'), build_hardware(values, backend='numba')


def hop_script(charge_ma, charge_periods, hold_periods, release_periods, periods):
    """(current mA, pulse µs or None) per period: charge, engage, torque off, release, ..."""
    cycle = charge_periods + hold_periods
    out = []
    for k in range(periods):
        phase = k % cycle
        current = charge_ma if phase < charge_periods else 0.0
        pulse = None
        if phase == charge_periods:
            pulse = 1600.0
        elif phase == charge_periods + release_periods:
            pulse = 1500.0
        out.append((current, pulse))
    return out


def run_both(script, every=1, **changes):
    ref, fast = pair(**changes)
    samples = []
    for k, (current, pulse) in enumerate(script):
        for hw in (ref, fast):
            assert hw.command_current(current) == ''
            if pulse is not None:
                assert hw.command_pulse(pulse) == ''
            hw.advance()
        assert fast.feedback() == ref.feedback(), k
        assert fast.time_ns == ref.time_ns
        assert fast.epos2.samples_taken == ref.epos2.samples_taken
        if k % every == 0:
            a, b = ref.state(), fast.state()
            assert b.in_contact == a.in_contact, k
            assert b.brake_locked == a.brake_locked, k
            for name in FIELDS:
                assert getattr(b, name) == pytest.approx(getattr(a, name), rel=1e-9, abs=1e-9), (
                    k,
                    name,
                )
        samples.append(ref.feedback())
    return ref, fast, samples


@pytest.mark.parametrize('brake_model', ['ideal', 'servo'])
def test_compiled_period_equals_the_reference_over_several_hops(brake_model):
    script = hop_script(3500.0, 450, 250, 120, 4000)
    ref, fast, _ = run_both(script, **{'physics.brake_model': brake_model})
    # it did hop: forward motion, several locks (counted on the reference's flywheel speed)
    assert ref.state().x > 0.05
    assert fast.sim.solver_fallbacks == ref.sim.solver_fallbacks == 0
    assert fast.servo.pulse_us == ref.servo.pulse_us
    assert fast.servo.angle == pytest.approx(ref.servo.angle, abs=1e-12)
    assert fast.epos2.current_ma == pytest.approx(ref.epos2.current_ma, rel=1e-12)


def test_compiled_period_counts_the_same_locks():
    script = hop_script(3500.0, 450, 250, 120, 3000)
    ref, fast = pair()
    locks = [0, 0]
    for current, pulse in script:
        for i, hw in enumerate((ref, fast)):
            hw.command_current(current)
            if pulse is not None:
                hw.command_pulse(pulse)
            hw.advance()
            locks[i] += hw.state().brake_locked
    assert locks[0] == locks[1] >= 4


@pytest.mark.parametrize('brake_model', ['ideal', 'servo'])
def test_compiled_period_equals_the_reference_with_slew_noise_and_frames(brake_model):
    changes = {
        'physics.brake_model': brake_model,
        'epos2.current_slew_rate': 2e6,
        'epos2.current_noise_ma': 3.0,
        'epos2.seed': 11,
        'epos2.max_speed_rpm': 1500.0,
        'servo.frame_period': 0.0,
    }
    run_both(hop_script(-2500.0, 300, 200, 100, 1500), every=3, **changes)


def test_reset_and_commands_agree():
    ref, fast = pair()
    for hw in (ref, fast):
        hw.command_current(4000)
        hw.command_pulse(1600)
        for _ in range(150):
            hw.advance()
        hw.reset()
        assert hw.feedback() == (0, 0, 0, 0x0137)
        hw.command_current(1000)
        for _ in range(20):
            hw.advance()
    assert fast.feedback() == ref.feedback()
    a, b = ref.state(), fast.state()
    for name in FIELDS:
        assert getattr(b, name) == pytest.approx(getattr(a, name), rel=1e-9, abs=1e-12)
    assert fast.resets == ref.resets == 1
    assert fast.servo.pulse_us == ref.servo.pulse_us == ref.servo.release_pulse_us
    # a state() call clears the interval accumulators on both
    assert ref.state().normal_impulse == fast.state().normal_impulse == 0.0


@settings(max_examples=25, deadline=None)
@given(
    brake_model=st.sampled_from(['ideal', 'servo']),
    charge=st.floats(500.0, 5000.0),
    charge_periods=st.integers(50, 600),
    hold_periods=st.integers(60, 300),
    release_fraction=st.floats(0.2, 0.95),
)
def test_random_hop_scripts_agree(
    brake_model, charge, charge_periods, hold_periods, release_fraction
):
    release = max(1, math.floor(hold_periods * release_fraction))
    script = hop_script(charge, charge_periods, hold_periods, release, 1200)
    run_both(script, every=7, **{'physics.brake_model': brake_model})


def test_unknown_backend_is_rejected():
    with pytest.raises(ValueError, match='backend'):
        build_hardware(defaults(SIM_SPECS), backend='fortran')
