"""The compensated brake trigger (robbit_control.lock_prediction), ROS-free, against a plant.

The plant is written here from the model the trigger assumes, independently of its code: the
flywheel's relative speed ω_rel grows by the applied torque over I_R plus a body drift; the
torque applies ``torque_delay`` after its sample; the encoder reports the mean speed over a
5 ms window; a brake command reaches the servo after ``servo_latency``, is taken at the next
frame boundary and locks ``servo_travel_time`` later, setting ω_rel to zero.
"""

import math

import pytest

from robbit_control.lock_prediction import (
    HISTORY,
    CompensatedCycle,
    CompensationParams,
    RampFit,
    make_cycle,
)
from robbit_control.msi import MsiCycle, MsiParams, impulse_gain

GAIN = impulse_gain(3e-3, 1.5e-3)
LIMIT = 0.059
DT = 1e-3
WINDOW = 5  # encoder samples averaged


def run_plant(cycle, torque, drift, frame_phase=0.0, hops=6, latency=0.002, act=0.0025,
              frame=0.02, travel=0.057, duration=4.0):  # fmt: skip
    """Lock impulses [N*m*s] of ``hops`` brakes; drift(t) [rad/s^2] is the body's share."""
    fine = 1e-4  # plant step
    omega = 0.0
    history = [0.0] * (WINDOW * 10)  # the plant's speed at the last fine steps
    commands = []  # (time it applies, torque)
    servo_at = None  # pulse reaches the servo
    lock_at = None
    locks = []
    applied = 0.0
    t = 0.0
    brake = False
    for k in range(int(duration / DT)):
        t = k * DT
        measured = sum(history[-WINDOW * 10 :]) / (WINDOW * 10)
        out = cycle.update(t, measured)
        commands.append((t + act, float(out.torque[0])))
        if bool(out.brake[0]) and not brake and servo_at is None and lock_at is None:
            servo_at = t + latency
            boundary = frame_phase + frame * math.ceil((servo_at - frame_phase) / frame)
            lock_at = boundary + travel
        brake = bool(out.brake[0])
        for j in range(10):
            tf = t + j * fine
            while commands and commands[0][0] <= tf + 1e-12:
                applied = commands.pop(0)[1]
            if lock_at is not None and tf >= lock_at - 1e-12:
                locks.append(GAIN * omega)
                omega = 0.0
                lock_at = servo_at = None
            omega += (applied / 1.5e-3 + drift(tf)) * fine
            history.append(omega)
        del history[: len(history) - WINDOW * 10]
        if len(locks) >= hops:
            break
    return locks


def params(torque=0.384):
    return MsiParams(torque=torque, impulse_limit=LIMIT, impulse_gain=GAIN)


@pytest.mark.parametrize('drift', [0.0, 40.0, -40.0])
@pytest.mark.parametrize('torque', [0.16, 0.384])
def test_impulse_at_the_lock_is_the_limit_where_the_plain_trigger_drifts(torque, drift):
    body = lambda t: drift  # noqa: E731
    cycle = CompensatedCycle(params(torque), CompensationParams())
    compensated = run_plant(cycle, torque, body, duration=6.0)
    plain = run_plant(MsiCycle(params(torque)), torque, body, duration=6.0)
    assert len(compensated) >= 4
    errors = [(impulse - LIMIT) / LIMIT for impulse in compensated[1:]]
    assert max(abs(e) for e in errors) < 0.005, errors
    if drift:  # the plain trigger's lock is off by the drift over the servo's travel
        plain_errors = [(impulse - LIMIT) / LIMIT for impulse in plain[1:]]
        assert min(abs(e) for e in plain_errors) > 0.02, plain_errors


def test_a_varying_drift_is_steered_out():
    # the body's share swings by +-60 rad/s^2 four times a second: predicted from the recent
    # ramp, the steering torque takes up what the prediction missed
    def body(t):
        return 60.0 * math.sin(2.0 * math.pi * t / 0.25)

    def errors(cycle):
        locks = run_plant(cycle, 0.384, body, hops=10)
        return sorted(abs(impulse - LIMIT) / LIMIT for impulse in locks[1:])

    compensated = errors(CompensatedCycle(params(), CompensationParams()))
    plain = errors(MsiCycle(params()))
    # a harsher drift than the sim's (there: within 0.5 %); the median hop stays within
    # 0.5 %, the worst below the plain trigger's worst
    median = len(compensated) // 2
    assert compensated[median] < 0.005 and compensated[median] < plain[median] / 5, compensated
    assert compensated[-1] < plain[-1], (compensated, plain)


def test_the_frame_phase_is_learnt_from_the_locks():
    cycle = CompensatedCycle(params(), CompensationParams())
    locks = run_plant(cycle, 0.384, lambda t: 0.0, frame_phase=0.007, hops=6)
    assert cycle.locks_seen >= 5
    assert cycle.frame_phase == pytest.approx(0.007, abs=0.0015)
    errors = [(impulse - LIMIT) / LIMIT for impulse in locks[2:]]
    assert max(abs(e) for e in errors) < 0.005, errors


def test_no_servo_frame_and_other_delays():
    comp = CompensationParams(servo_frame_period=0.0, servo_latency=0.004, torque_delay=0.001)
    cycle = CompensatedCycle(params(), comp)
    locks = run_plant(cycle, 0.384, lambda t: 20.0, frame=1e-9, latency=0.004, act=0.001)
    errors = [(impulse - LIMIT) / LIMIT for impulse in locks[1:]]
    assert max(abs(e) for e in errors) < 0.005, errors


def test_the_brake_goes_out_ahead_and_the_torque_stays_on_until_the_lock():
    cycle = CompensatedCycle(params(), CompensationParams())
    speed = 0.0
    armed_at = cut_at = None
    torque = 0.384
    for k in range(400):
        t = k * DT
        speed += torque / 1.5e-3 * DT  # the plant follows the command (no delays here)
        out = cycle.update(t, speed)
        torque = float(out.torque[0])
        if out.brake[0] and armed_at is None:
            armed_at = t
            assert out.torque[0] > 0.0 and not out.triggered[0]
        if out.triggered[0]:
            cut_at = t
            assert out.torque[0] == 0.0
            assert out.impulse[0] == pytest.approx(LIMIT, rel=0.02)  # the predicted lock
            break
    assert armed_at is not None and cut_at is not None
    lock = cycle.lock_time
    assert lock - armed_at > 0.057  # a frame wait and the travel ahead
    assert 0.0 < lock - cut_at < 0.005  # the torque went off just before the lock


def test_a_short_ramp_fires_plain():
    # the limit is passed before the ramp fit is long enough: the plain trigger fires
    cycle = CompensatedCycle(params(), CompensationParams(ramp_window=0.5))
    speed = 0.0
    for k in range(400):
        speed += 400.0 * DT
        out = cycle.update(k * DT, speed)
        if out.triggered[0]:
            assert speed * GAIN >= LIMIT
            assert out.impulse[0] == pytest.approx(speed * GAIN)
            return
        assert not out.brake[0]
    pytest.fail('never fired')


def test_a_step_in_the_ramp_starts_the_fit_afresh():
    cycle = CompensatedCycle(params(), CompensationParams())
    for k in range(30):
        cycle.update(k * DT, 100.0 * k * DT)
    assert cycle._ramp.count == 30
    cycle.update(30 * DT, 3.0 + 100.0 * 30 * DT)  # a touchdown impact: +3 rad/s at once
    assert cycle._ramp.count == 1


def test_per_sample_state_stays_bounded():
    cycle = CompensatedCycle(params(), CompensationParams())
    speed = 0.0
    for k in range(5000):
        speed = 0.0 if speed * GAIN > 1.1 * LIMIT else speed + 256.0 * DT
        cycle.update(k * DT, speed)
    assert len(cycle._history) <= HISTORY
    assert cycle.hop[0] > 5


def test_reset_disarms_and_keeps_hops_and_the_phase():
    cycle = CompensatedCycle(params(), CompensationParams())
    speed = 0.0
    k = 0
    while not cycle.armed:
        speed += 256.0 * DT
        cycle.update(k * DT, speed)
        k += 1
    cycle.frame_phase = 0.003
    cycle.hop[0] = 4
    cycle.reset(keep_hops=True)
    assert not cycle.armed and cycle.hop[0] == 4 and cycle.frame_phase == 0.003
    out = cycle.update(k * DT, speed)
    assert not out.brake[0] and out.torque[0] == pytest.approx(0.384)


def test_ramp_fit_is_exact_on_a_line_and_weights_recent_samples():
    fit = RampFit(0.01)
    for k in range(50):
        fit.add(0.3 + k * DT, 2.0 + 150.0 * k * DT)
    assert fit.slope == pytest.approx(150.0, rel=1e-9)
    assert fit.residual(0.3 + 50 * DT, 2.0 + 150.0 * 50 * DT) == pytest.approx(0.0, abs=1e-9)
    fit.clear()
    for k in range(200):  # slope 10, then 100 for the last 50 ms
        t = k * DT
        fit.add(t, 10.0 * t if k < 150 else 1.5 + 100.0 * (t - 0.15))
    assert fit.slope == pytest.approx(100.0, rel=0.05)
    assert RampFit(0.01).slope == 0.0


def test_lock_after_takes_the_next_frame_boundary():
    cycle = CompensatedCycle(params(), CompensationParams())
    assert cycle.lock_after(0.100) == pytest.approx((0.120 + 0.057, 0.018))
    cycle.frame_phase = 0.005
    assert cycle.lock_after(0.100)[0] == pytest.approx(0.105 + 0.057)
    flat = CompensatedCycle(params(), CompensationParams(servo_frame_period=0.0))
    assert flat.lock_after(0.1) == pytest.approx((0.1 + 0.002 + 0.057, 0.0))


@pytest.mark.parametrize(
    ('field', 'value'),
    [('servo_travel_time', -0.01), ('servo_latency', math.nan), ('ramp_window', 0.0)],
)
def test_compensation_params_refuse_bad_values(field, value):
    with pytest.raises(ValueError, match=field):
        CompensationParams(**{field: value})


def test_make_cycle():
    assert isinstance(make_cycle('plain', params(), CompensationParams()), MsiCycle)
    assert isinstance(make_cycle('compensated', params(), CompensationParams()), CompensatedCycle)
    with pytest.raises(ValueError, match='trigger must be one of'):
        make_cycle('early', params(), CompensationParams())
