"""MSI cycle (robbit_control.msi), plain pytest: timing of trigger, hold, release; validation;
the vectorised form agrees with n independent scalar cycles, and one robot's float path
(n=1, the node's) with the vector path."""

import numpy as np
import pytest

from robbit_control.msi import CHARGING, DISCHARGING, HOLD, MsiCycle, MsiParams, impulse_gain

GAIN = impulse_gain(3e-3, 1.5e-3)
DT = 1e-3


def test_impulse_gain_is_the_reduced_inertia():
    assert pytest.approx(1e-3) == GAIN
    with pytest.raises(ValueError, match='inertia_body'):
        impulse_gain(0.0, 1.5e-3)


@pytest.mark.parametrize(
    ('kwargs', 'reason'),
    [
        ({'impulse_limit': 0.0}, 'impulse_limit must be > 0'),
        ({'hold_time': -0.1, 'release_delay': 0.0}, 'hold_time'),
        ({'release_delay': 0.2, 'hold_time': 0.1}, 'brake still locks'),
        ({'impulse_gain': 0.0}, 'impulse_gain'),
        ({'torque': float('nan')}, 'torque must be finite'),
        ({'torque': np.ones(3), 'impulse_limit': np.ones(4) * 0.05}, 'do not broadcast'),
    ],
)
def test_params_reject_impossible_values_with_a_reason(kwargs, reason):
    with pytest.raises(ValueError, match=reason):
        MsiParams(**kwargs)


def run_ramp(cycle, slope, duration, t0=0.0):
    """Drive the cycle with ω_rel = slope·(t − t_charge) restarting at 0 after each brake."""
    outs, omega, times = [], 0.0, t0 + np.arange(0.0, duration, DT)
    for t in times:
        out = cycle.update(t, omega)
        outs.append(out)
        omega = 0.0 if out.triggered[0] else omega + (slope * DT if out.torque[0] > 0 else 0.0)
    return times, outs


def test_cycle_triggers_at_first_sample_past_the_limit_then_holds_and_releases():
    p = MsiParams(
        torque=0.16, impulse_limit=0.058, hold_time=0.1, release_delay=0.05, impulse_gain=GAIN
    )
    cycle = MsiCycle(p)
    omega_at = lambda k: 0.5 * k  # rad/s per sample  # noqa: E731
    k_lim = int(np.ceil(0.058 / GAIN / 0.5))  # first sample with dζ >= dζ_lim
    fired_at = None
    for k in range(k_lim + 1):
        out = cycle.update(k * DT, omega_at(k))
        if out.triggered[0]:
            fired_at = k
            break
        assert out.torque[0] == 0.16 and not out.brake[0]
    assert fired_at == k_lim
    assert out.brake[0] and out.torque[0] == 0.0 and out.hop[0] == 1
    assert out.impulse[0] == pytest.approx(GAIN * omega_at(k_lim))
    assert out.stance_time[0] == pytest.approx(k_lim * DT)
    t_fire = k_lim * DT
    levels = []
    for j in range(1, 121):
        out = cycle.update(t_fire + j * DT, 0.0)
        levels.append((j, bool(out.brake[0]), float(out.torque[0]), int(out.phase[0])))
    # Brake held until release_delay, torque 0 until hold_time, then T again, charging.
    assert all(b for j, b, _, _ in levels if j * DT < 0.05 - 1e-9)
    assert not any(b for j, b, _, _ in levels if j * DT >= 0.05 + 1e-9)
    assert all(tq == 0.0 for j, _, tq, _ in levels if j * DT < 0.1 - 1e-9)
    assert all(tq == 0.16 and ph == CHARGING for j, _, tq, ph in levels if j * DT > 0.1 + 1e-9)


def test_zero_release_delay_still_sends_one_engage_sample():
    cycle = MsiCycle(
        MsiParams(impulse_limit=0.01, hold_time=0.0, release_delay=0.0, impulse_gain=GAIN)
    )
    cycle.update(0.0, 0.0)
    out = cycle.update(DT, 20.0)
    assert out.triggered[0] and out.brake[0]
    out = cycle.update(2 * DT, 0.0)
    assert not out.brake[0] and out.phase[0] == CHARGING


def test_stance_time_counts_from_torque_on_after_the_hold():
    cycle = MsiCycle(
        MsiParams(impulse_limit=0.05, hold_time=0.1, release_delay=0.05, impulse_gain=GAIN)
    )
    times, outs = run_ramp(cycle, slope=500.0, duration=1.0, t0=2.0)
    fired = [(t, o) for t, o in zip(times, outs) if o.triggered[0]]
    assert len(fired) >= 3
    # Ramp 500 rad/s² reaches 50 rad/s after 0.1 s of torque: every stance the same length.
    stances = [o.stance_time[0] for _, o in fired]
    assert stances == pytest.approx([stances[0]] * len(stances), abs=1.5 * DT)
    assert stances[0] == pytest.approx(0.1, abs=1.5 * DT)
    assert [int(o.hop[0]) for _, o in fired] == list(range(1, len(fired) + 1))


def test_reset_and_parameter_swap():
    cycle = MsiCycle(MsiParams(impulse_limit=0.01, impulse_gain=GAIN))
    cycle.update(0.0, 0.0)
    cycle.update(DT, 20.0)
    assert cycle.phase[0] == HOLD
    cycle.reset(keep_hops=True)
    assert cycle.phase[0] == CHARGING and cycle.hop[0] == 1
    cycle.params = MsiParams(torque=0.3, impulse_limit=0.05, impulse_gain=GAIN)
    out = cycle.update(1.0, 20.0)  # a fresh stance: 20 rad/s is below the new limit
    assert out.torque[0] == 0.3 and not out.triggered[0]
    cycle.reset()
    assert cycle.hop[0] == 0


def test_vectorised_batch_equals_independent_scalar_cycles():
    rng = np.random.default_rng(3)
    n = 900
    torque = rng.uniform(0.1, 0.3, n)
    limit = rng.uniform(0.04, 0.07, n)
    batch = MsiCycle(MsiParams(torque=torque, impulse_limit=limit, impulse_gain=GAIN), n=n)
    picks = [0, 17, 450, 899]
    singles = {
        i: MsiCycle(MsiParams(torque=torque[i], impulse_limit=limit[i], impulse_gain=GAIN))
        for i in picks
    }
    omega = np.zeros(n)
    for k in range(1500):
        t = k * 1e-3
        out = batch.update(t, omega)
        for i, single in singles.items():
            s = single.update(t, omega[i])
            assert s.torque[0] == out.torque[i]
            assert s.brake[0] == out.brake[i]
            assert s.triggered[0] == out.triggered[i]
            assert s.hop[0] == out.hop[i]
        omega = np.where(out.triggered, 0.0, omega + out.torque / 1.5e-3 * 1e-3)
    assert out.hop.min() >= 1  # every robot braked at least once


OUTPUT_FIELDS = (
    'torque',
    'brake',
    'triggered',
    'impulse',
    'stance_time',
    'hop',
    'dzeta',
    'phase',
    'missed',
)


@pytest.mark.parametrize('seed', range(3))
def test_one_robot_float_path_equals_the_vector_path(seed):
    """n=1 runs on Python floats, n=2 on arrays: both robots of the pair get the single
    robot's input, and every output field must agree at every sample, through triggers,
    missed locks (the speed kept past the limit), fresh stances past the limit (reset),
    parameter swaps and NaN/inf samples."""
    rng = np.random.default_rng(seed)
    params = MsiParams(torque=0.16, impulse_limit=0.058, release_delay=0.05, impulse_gain=GAIN)
    one, pair = MsiCycle(params, n=1), MsiCycle(params, n=2)
    omega, kinds = 0.0, set()
    for k in range(6000):
        t = k * DT
        event = rng.random()
        if event < 0.002:
            keep = bool(rng.integers(2))
            one.reset(keep_hops=keep)
            pair.reset(keep_hops=keep)
            kinds.add('reset')
        elif event < 0.003:
            swap = MsiParams(
                torque=float(rng.uniform(0.1, 0.3)),
                impulse_limit=float(rng.uniform(0.04, 0.07)),
                release_delay=0.05,
                impulse_gain=GAIN,
            )
            one.params, pair.params = swap, swap
        sample = omega
        if event > 0.998:
            sample = float(rng.choice([np.nan, np.inf, -np.inf]))
        a, b = one.update(t, sample), pair.update(t, np.full(2, sample))
        for name in OUTPUT_FIELDS:
            x, y = getattr(a, name), getattr(b, name)
            assert x.shape == (1,) and x.dtype == y.dtype, (k, name)
            np.testing.assert_array_equal(x, y[:1], err_msg=f'sample {k}: {name}')
            np.testing.assert_array_equal(y[:1], y[1:], err_msg=f'sample {k}: {name}')
        kinds.update({'trigger'} if a.triggered[0] else set())
        kinds.update({'discharging'} if a.phase[0] == DISCHARGING else set())
        kinds.update({'missed'} if a.missed[0] > 0 else set())
        if a.triggered[0] and rng.random() < 0.3:
            omega += 5.0  # the lock failed: still past the limit when the hold ends
        elif a.triggered[0]:
            omega = 0.0
        else:
            omega += float(a.torque[0]) / 1.5e-3 * DT * rng.uniform(0.5, 1.5)
    assert {'reset', 'trigger', 'discharging', 'missed'} <= kinds


def test_update_is_cheap_for_a_sweep_batch():
    """Not a timing assertion: one update of 900 robots is a handful of numpy ops."""
    cycle = MsiCycle(MsiParams(torque=np.full(900, 0.16), impulse_gain=GAIN), n=900)
    out = cycle.update(0.0, np.zeros(900))
    assert out.torque.shape == (900,) and out.brake.dtype == bool


def test_fresh_stance_past_the_limit_discharges_instead_of_a_wild_brake():
    """Issue 13 item 9: after a reset (stale encoder, ~/enable) with ω_rel already above the
    trigger speed, no brake at once: torque −T until dζ < dζ_lim, then a normal stance whose
    brake transfers dζ_lim (one sample's charge over it at most)."""
    params = MsiParams(torque=0.16, impulse_limit=0.059, impulse_gain=GAIN)
    cycle = MsiCycle(params)
    speed = 2.0 * 0.059 / GAIN  # twice the trigger speed: the 0.114 N*m*s brake of the issue
    cycle.reset(keep_hops=True)
    t, omega, torques = 0.0, speed, []
    for _ in range(5000):
        out = cycle.update(t, omega)
        assert not out.triggered[0] or out.impulse[0] < 0.059 + GAIN * 0.16 / 1.5e-3 * DT * 2
        if out.triggered[0]:
            break
        torques.append((int(out.phase[0]), float(out.torque[0])))
        assert not out.brake[0]
        omega += out.torque[0] / 1.5e-3 * DT  # the free flywheel under the motor torque
        t += DT
    else:
        raise AssertionError('never braked')
    phases = [phase for phase, _ in torques]
    assert phases[0] == DISCHARGING and phases[-1] == CHARGING
    assert all(torque == -0.16 for phase, torque in torques if phase == DISCHARGING)
    assert all(torque == 0.16 for phase, torque in torques if phase == CHARGING)
    assert cycle.hop[0] == 1 and out.impulse[0] == pytest.approx(0.059, rel=0.01)


def test_a_fresh_stance_below_the_limit_charges_at_once():
    cycle = MsiCycle(MsiParams(torque=0.16, impulse_limit=0.059, impulse_gain=GAIN))
    cycle.reset()
    out = cycle.update(0.0, 0.5 * 0.059 / GAIN)
    assert out.phase[0] == CHARGING and out.torque[0] == 0.16


def test_a_missed_lock_discharges_to_half_the_limit_before_the_next_brake():
    """Issue 13: a brake that did not lock (ω_rel still past the trigger speed when the hold
    ends) must not fire again at once, or the plate, not back out yet, never locks and the
    robot brakes every hold time for ever: torque −T to half the limit, then a normal charge
    whose brake transfers dζ_lim."""
    limit, torque = 0.059, 0.16
    cycle = MsiCycle(MsiParams(torque=torque, impulse_limit=limit, impulse_gain=GAIN))
    trigger_speed = limit / GAIN
    t, omega = 0.0, 0.9 * trigger_speed
    log = []
    for _ in range(20000):
        out = cycle.update(t, omega)
        log.append((t, int(out.phase[0]), float(out.torque[0]), bool(out.triggered[0])))
        if out.hop[0] == 2:
            break
        if cycle.hop[0] == 1 and out.phase[0] == HOLD:
            omega = 1.2 * trigger_speed  # the first brake slipped: the flywheel still spins
        else:
            omega += out.torque[0] / 1.5e-3 * DT
        t += DT
    else:
        raise AssertionError('no second brake')
    fired = [t for t, _phase, _torque, triggered in log if triggered]
    assert len(fired) == 2 and fired[1] - fired[0] > 0.1 + 0.05  # not at the end of the hold
    hold_end = next(t for t, phase, _, _ in log if t > fired[0] and phase != HOLD)
    assert hold_end == pytest.approx(fired[0] + 0.1, abs=DT)
    after = [(phase, tq) for t, phase, tq, _ in log if hold_end <= t < fired[1]]
    assert after[0] == (DISCHARGING, -torque)
    assert {phase for phase, _ in after} == {DISCHARGING, CHARGING}
    # charging again only once below half the limit
    resumed = next(i for i, (phase, _) in enumerate(after) if phase == CHARGING)
    assert all(phase == CHARGING for phase, _ in after[resumed:])
    assert cycle.missed[0] == 1 and out.missed[0] == 1
    assert out.impulse[0] == pytest.approx(limit, rel=0.01)
    # the omega at the resume was below half the limit's speed
    omega_resume = 1.2 * trigger_speed - torque / 1.5e-3 * DT * resumed
    assert omega_resume < 0.5 * trigger_speed + torque / 1.5e-3 * DT
