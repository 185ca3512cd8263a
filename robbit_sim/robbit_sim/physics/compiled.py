"""Compiled (numba) kernels of the time-stepper, the device models and the sweep's MSI cycle.

The numpy `Simulator` (simulator.py, contact.py) is the reference; these kernels do the same
arithmetic in the same order, one robot at a time, so they agree with it to round-off (the
tests check it: test_physics.py runs its tests on both backends, test_compiled.py compares
random controls, the hardware period and sweep CSVs).

One implementation for 1 and N robots: `_step` advances one robot by one dt on scalars, and
every kernel loops over the robots inside compiled code (n = 1 is the single robot). A numba
call costs ~0.5-1 µs of dispatch, so the kernels that matter for speed run many steps per call:

- `step_batch`: one step of n robots (`Simulator.step` with backend 'numba');
- `run_hold`: many steps of n robots with fixed torque and brake level (`Simulator.run`);
- `hardware_period`: one control period of `SimulatedHardware` (physics + EPOS2 current loop
  and encoder latch + servo plate, per physics step);
- `msi_chunk`: a sweep chunk, n robots from rest over the whole run with the MSI control cycle
  (robbit_control.msi.MsiCycle, same decisions) evaluated at every physics step.

State of a batch: a (N_ROWS, n) float64 array, rows q (x, y, φ, θ), u (ẋ, ẏ, φ̇, θ̇), then the
brake: last command (ideal model), plate position in steps, plate blocking, pin locked (servo
model), stored as floats. Parameters: a float64 vector built by `physics_vector(params)`.

Foot shape: the disc (σ = (−a sin φ, a cos φ − R)) or the ellipse (shape.Ellipse). The choice is
made once per kernel call, outside the robot and step loops: every kernel's body is an
inline='always' function of a literal `ellipse` flag, called twice (`if ellipse: body(True)
else: body(False)`), so each branch is compiled with its contact function folded in and the
disc's hot loop is the disc's alone (bench/bench_physics.py measures it).
Kernels are compiled with cache=True (see _jit.py for where the cache goes) and nogil=True,
so threads can run chunks in parallel.
"""

from __future__ import annotations

import math
import os

import numpy as np

from . import _jit

_jit.configure(os.path.dirname(os.path.abspath(__file__)))

import numba  # noqa: E402  (after the cache directory is chosen)

from .contact import _VEL_TOL  # noqa: E402

# rows of the state array
X, Y, PHI, TH, XD, YD, PHID, THD, PREV_BRAKE, PLATE, BLOCKING, LOCKED = range(12)
N_ROWS = 12

# info rows of one step: normal, tangential impulse [N·s], locked (0/1), lock impulse [N·m·s]
INFO_LN, INFO_LT, INFO_LOCK, INFO_LOCK_IMPULSE = range(4)
N_INFO = 4

_JIT = dict(cache=True, nogil=True, error_model='numpy')


SHAPE_DISC, SHAPE_ELLIPSE = 0.0, 1.0
PP_SHAPE = 18  # index of the shape flag in the parameter vector


def physics_vector(params, shape) -> np.ndarray:
    """Parameter vector of the kernels from RobotParams and an OffCentredDisc or Ellipse."""
    p = params
    ellipse = shape.kind == 'ellipse'
    A, B = shape.semi_axes
    return np.array(
        [
            p.dt,
            1.0 / p.mass,
            1.0 / p.body_inertia,
            1.0 / (p.body_inertia + p.flywheel_inertia),
            p.flywheel_inertia / (p.body_inertia + p.flywheel_inertia),
            1.0 / p.body_inertia + 1.0 / p.flywheel_inertia,
            p.dt * p.gravity,
            p.friction,
            1.0 if p.brake_model == 'servo' else 0.0,
            2.0 * math.pi / p.brake_pins,
            float(round(p.servo_travel_time / p.dt)),
            shape.eccentricity,
            0.0 if ellipse else shape.radius,
            p.flywheel_inertia,
            p.mass,
            p.body_inertia,
            p.gravity,
            shape.rest_height(),
            SHAPE_ELLIPSE if ellipse else SHAPE_DISC,
            A * A,
            B * B,
        ]
    )


@numba.njit(inline='always', **_JIT)
def _params(pp):
    return (
        pp[0],
        pp[1],
        pp[2],
        pp[3],
        pp[4],
        pp[5],
        pp[6],
        pp[7],
        pp[8] != 0.0,
        pp[9],
        pp[10],
        pp[11],
        pp[12],
        pp[13],
        pp[19],
        pp[20],
    )


@numba.njit(inline='always', **_JIT)
def _load(S, j):
    return (
        S[0, j],
        S[1, j],
        S[2, j],
        S[3, j],
        S[4, j],
        S[5, j],
        S[6, j],
        S[7, j],
        S[8, j],
        S[9, j],
        S[10, j],
        S[11, j],
    )


@numba.njit(inline='always', **_JIT)
def _store(S, j, s):
    S[0, j] = s[0]
    S[1, j] = s[1]
    S[2, j] = s[2]
    S[3, j] = s[3]
    S[4, j] = s[4]
    S[5, j] = s[5]
    S[6, j] = s[6]
    S[7, j] = s[7]
    S[8, j] = s[8]
    S[9, j] = s[9]
    S[10, j] = s[10]
    S[11, j] = s[11]


@numba.njit(inline='always', **_JIT)
def _contact(cn, ct, Gnn, Gnt, Gtt, mu, active, det):
    """contact.solve_contact for one robot: (Λ_n, Λ_t, fallback used)."""
    if cn >= 0.0 or not active:
        return 0.0, 0.0, False
    if mu == 0.0:
        return max(-cn / Gnn, 0.0), 0.0, False
    inv_det = 1.0 / det
    ln_st = (Gnt * ct - Gtt * cn) * inv_det
    lt_st = (Gnt * cn - Gnn * ct) * inv_det
    if abs(lt_st) <= mu * ln_st:
        return ln_st, lt_st, False
    smu = math.copysign(mu, lt_st)
    den = Gnn + smu * Gnt
    if den > 0.0:
        ln_sl = -cn / den
        return ln_sl, smu * ln_sl, False
    ln_ot = cn / (smu * Gnt - Gnn)
    ct_ot = ct + (Gnt - smu * Gtt) * ln_ot
    if ln_ot >= 0.0 and smu * ct_ot >= -mu * _VEL_TOL:
        return ln_ot, -smu * ln_ot, False
    ln_fb = max(ln_st, 0.0)
    return ln_fb, min(max(lt_st, -mu * ln_fb), mu * ln_fb), True


@numba.njit(inline='always', **_JIT)
def _support(phi, a, R, A2, B2, ellipse):
    """σ = (σ_x, σ_y) of the disc or (ellipse, a literal at every call site) the ellipse."""
    if ellipse:
        sn, cs = math.sin(phi), math.cos(phi)
        k = math.sqrt(A2 * (sn * sn) + B2 * (cs * cs))
        return -a * sn + (B2 - A2) * sn * cs / k, a * cs - k
    return -a * math.sin(phi), a * math.cos(phi) - R


@numba.njit(inline='always', **_JIT)
def _step(s, P, torque, brake, ellipse):
    """One dt of one robot (Simulator.step). s: the 12 state values, P: `_params`;
    ellipse: the foot (a literal True/False at every call site, see the module docstring).

    Returns (new state, Λ_n, Λ_t, locked, lock impulse, fallback used).
    """
    return _step_h(s, P, torque, brake, ellipse, P[0], P[6], 0)


@numba.njit(inline='always', **_JIT)
def _step_h(s, P, torque, brake, ellipse, h, hg, contact):
    """`_step` over a step of h [s] (hg = h·g): the one time-stepper rule, also for the
    pieces of a step that `shoot_segments` cuts at a lock or a touchdown instant. contact:
    0 active when the gap is closed at the start (the sim's rule), 1 active, -1 inactive
    (`shoot_segments` times a touchdown itself)."""
    inv_m, inv_IS, inv_I_locked, lock_share, th_gain = P[1:6]
    mu = P[7]
    servo, pitch, n_travel, a, R, I_R, A2, B2 = P[8:]
    x, y, phi, th, xd, yd, phid, thd, prev, plate, blocking, locked = s

    hT = h * torque
    yd_f = yd - hg
    phid_f = phid - inv_IS * hT
    thd_f = thd + th_gain * hT

    catch = False
    snap = 0.0
    if servo:
        blocked = brake if n_travel == 0.0 else blocking != 0.0
        idx_now = math.floor(th / pitch - 0.5)
        idx_next = math.floor((th + h * thd_f) / pitch - 0.5)
        catch = blocked and locked == 0.0 and idx_next != idx_now
        lock = blocked and (locked != 0.0 or catch)
        locked = 1.0 if lock else 0.0
        snap = (max(idx_now, idx_next) + 0.5) * pitch
        if n_travel > 0.0:
            plate = plate + 1.0 if brake else plate - 1.0
            plate = min(max(plate, 0.0), n_travel)
            if plate == n_travel:
                blocking = 1.0
            elif plate == 0.0:
                blocking = 0.0
        else:
            blocking = 1.0 if brake else 0.0
    else:
        lock = brake and prev == 0.0
        prev = 1.0 if brake else 0.0

    if lock:
        phid_f = phid_f + lock_share * thd_f
        thd_f = 0.0
        k_rot = inv_I_locked
        k_th = 0.0
    else:
        k_rot = inv_IS
        k_th = inv_IS

    sx, sy = _support(phi, a, R, A2, B2, ellipse)
    active = contact > 0 or (contact == 0 and y + sy <= 0.0)
    cn = yd_f + sx * phid_f
    ct = xd - sy * phid_f
    Gnn = inv_m + k_rot * (sx * sx)
    Gtt = inv_m + k_rot * (sy * sy)
    Gnt = (-k_rot * sx) * sy
    det = inv_m * (Gnn + Gtt - inv_m)
    ln, lt, fallback = _contact(cn, ct, Gnn, Gnt, Gtt, mu, active, det)

    tau = sx * ln - sy * lt
    omega_R_before = phid + thd
    xd = xd + inv_m * lt
    yd = yd_f + inv_m * ln
    phid = phid_f + k_rot * tau
    thd = thd_f - k_th * tau
    x = x + h * xd
    y = y + h * yd
    phi = phi + h * phid
    th = th + h * thd
    if catch:
        th = snap
    lock_impulse = hT - I_R * (phid + thd - omega_R_before) if lock else 0.0
    return (
        (x, y, phi, th, xd, yd, phid, thd, prev, plate, blocking, locked),
        ln,
        lt,
        lock,
        lock_impulse,
        fallback,
    )


@numba.njit(inline='always', **_JIT)
def _step_batch(S, pp, torque, brake, info, ellipse):
    P = _params(pp)
    fallbacks = 0
    for j in range(S.shape[1]):
        s, ln, lt, lock, lock_impulse, fb = _step(_load(S, j), P, torque[j], brake[j], ellipse)
        _store(S, j, s)
        info[0, j] = ln
        info[1, j] = lt
        info[2, j] = 1.0 if lock else 0.0
        info[3, j] = lock_impulse
        fallbacks += fb
    return fallbacks


@numba.njit(**_JIT)
def step_batch(S, pp, torque, brake, info):
    """One step of every robot. torque (n,) [N·m], brake (n,) bool; info (N_INFO, n) out.

    Returns the number of contact-solver fallbacks.
    """
    if pp[PP_SHAPE] == SHAPE_ELLIPSE:
        return _step_batch(S, pp, torque, brake, info, True)
    return _step_batch(S, pp, torque, brake, info, False)


@numba.njit(inline='always', **_JIT)
def _run_hold(S, pp, torque, brake, steps, info, ellipse):
    P = _params(pp)
    fallbacks = 0
    for j in range(S.shape[1]):
        s = _load(S, j)
        T = torque[j]
        b = brake[j]
        ln = lt = lock_impulse = 0.0
        lock = False
        for _ in range(steps):
            s, ln, lt, lock, lock_impulse, fb = _step(s, P, T, b, ellipse)
            fallbacks += fb
        _store(S, j, s)
        info[0, j] = ln
        info[1, j] = lt
        info[2, j] = 1.0 if lock else 0.0
        info[3, j] = lock_impulse
    return fallbacks


@numba.njit(**_JIT)
def run_hold(S, pp, torque, brake, steps, info):
    """`steps` steps of every robot with fixed torque (n,) and brake level (n,).

    info (N_INFO, n) receives the last step's. Returns the number of solver fallbacks.
    """
    if pp[PP_SHAPE] == SHAPE_ELLIPSE:
        return _run_hold(S, pp, torque, brake, steps, info, True)
    return _run_hold(S, pp, torque, brake, steps, info, False)


# -- sweep chunk: the MSI cycle at every physics step -------------------------------------------

CHARGING = 0
HOLD = 1
DISCHARGING = 2
TIME_EPS = 1e-9  # as robbit_control.msi.TIME_EPS
MISSED_RESUME = 0.5  # as robbit_control.msi.MISSED_RESUME


@numba.njit(**_JIT)
def msi_chunk(S, pp, torque, limit, gain, hold, release, steps, window_start, events, n_events):
    """Run n robots from their state over `steps` steps with the MSI cycle (see _msi_chunk)."""
    if pp[PP_SHAPE] == SHAPE_ELLIPSE:
        return _msi_chunk(
            S, pp, torque, limit, gain, hold, release, steps, window_start, events, n_events, True
        )
    return _msi_chunk(
        S, pp, torque, limit, gain, hold, release, steps, window_start, events, n_events, False
    )


@numba.njit(inline='always', **_JIT)
def _msi_chunk(
    S, pp, torque, limit, gain, hold, release, steps, window_start, events, n_events, ellipse
):
    """Run n robots from their state over `steps` steps with the MSI cycle (MsiCycle semantics).

    At step k (time t = k·dt) the cycle sees θ̇ before the step, as the numpy sweep does.
    torque, limit: (n,) control β per robot; gain I_S I_R/(I_S+I_R) [kg·m²]; hold, release [s].
    events (n, cap, 3) out: (t, x before the step, dζ) of each brake trigger; n_events (n,)
    int64 out (may exceed cap: the caller must check). Returns (x at window_start (n,),
    steps without contact from window_start on (n,), solver fallbacks).
    """
    P = _params(pp)
    h = P[0]
    n = S.shape[1]
    cap = events.shape[1]
    x_start = np.zeros(n)
    airborne = np.zeros(n)
    fallbacks = 0
    for j in range(n):
        s = _load(S, j)
        T = torque[j]
        lim = limit[j]
        phase = CHARGING
        t_charge = math.nan
        t_trigger = -math.inf
        count = 0
        air = 0
        for k in range(steps):
            t = k * h
            if k == window_start:
                x_start[j] = s[0]
            dzeta = gain * s[7]
            if phase == DISCHARGING and dzeta < MISSED_RESUME * lim:
                phase = CHARGING
                t_charge = t
            if math.isnan(t_charge):
                t_charge = t
            since = t - t_trigger
            if phase == HOLD and since >= hold - TIME_EPS:
                # a missed lock (still past the limit): spin down first (MsiCycle's rule)
                phase = DISCHARGING if dzeta >= lim else CHARGING
                t_charge = t
            fired = phase == CHARGING and dzeta >= lim
            if fired:
                phase = HOLD
                t_trigger = t
                since = 0.0
                if count < cap:
                    events[j, count, 0] = t
                    events[j, count, 1] = s[0]
                    events[j, count, 2] = dzeta
                count += 1
            holding = phase == HOLD
            tq = 0.0 if holding else (-T if phase == DISCHARGING else T)
            brake = fired or (holding and since < release - TIME_EPS)
            s, ln, _lt, _lock, _lock_impulse, fb = _step(s, P, tq, brake, ellipse)
            fallbacks += fb
            if k >= window_start and not ln > 0.0:
                air += 1
        _store(S, j, s)
        n_events[j] = count
        airborne[j] = air
    return x_start, airborne, fallbacks


# -- SimulatedHardware: one control period with the device models ------------------------------

# float device state (dev)
(
    D_SETPOINT,
    D_ENABLED,
    D_CURRENT,
    D_SERVO_TIME,
    D_PULSE,
    D_PENDING,  # NaN: no pending pulse
    D_ANGLE,
    D_SERVO_BLOCKING,
    D_ACC_NORMAL,
    D_ACC_TANGENTIAL,
    D_ACC_LOCKED,
    D_SAMPLE_CURRENT,  # current at the last latch, before rounding and noise [mA]
    # snapshot of the state at the period boundary (SimulatedHardware.state)
    D_OUT,
) = range(13)
N_OUT = 13  # x, y, φ, ẋ, ẏ, φ̇, θ, θ̇, in_contact, normal, tangential, locked, energy
N_DEV = D_OUT + N_OUT

# int device state (ints)
(
    I_TIME_NS,
    I_SAMPLES,
    I_FRAMES,
    I_FB_COUNTS,  # latched feedback: counts, rpm, current mA, statusword
    I_FB_RPM,
    I_FB_CURRENT,
    I_FB_STATUS,
    I_RING_LEN,
    I_RING_HEAD,
    I_RING,  # ring of the last window+1 encoder counts
) = range(10)

# device parameters (dp)
(
    E_TORQUE_CONSTANT,
    E_GEAR,
    E_TAU,
    E_SLEW,  # <= 0: none
    E_MAX_RPM,  # <= 0: none
    E_CPR,
    E_SAMPLE_PERIOD,
    E_SAMPLE_PERIOD_NS,
    E_WINDOW,
    E_DT_NS,  # round(dt·1e9)
    E_STATUS_ON,
    E_STATUS_OFF,
    S_PULSE_MIN,
    S_PULSE_MAX,
    S_DEG_PER_US,
    S_SPEED,
    S_FRAME,
    S_RELEASE_ANGLE,
    S_ENGAGE_ANGLE,
    S_SERVO_PHYSICS,  # 1: brake level = side the pulse heads for (brake_model 'servo')
    S_MIDPOINT,
    S_ENGAGE_SIDE,
) = range(22)
N_DP = 22

RPM_PER_RAD_S = 60.0 / (2.0 * math.pi)


@numba.njit(inline='always', **_JIT)
def _current_loop(target, current, tau, slew, max_rpm, gear, theta_dot, dt):
    """Epos2Model's current loop over dt [s]: the new motor current [mA] from the setpoint
    `target` [mA] (speed limit max_rpm, first-order lag tau [s], slew [mA/s]; <= 0: none)."""
    if max_rpm > 0.0:
        rpm = theta_dot * gear * RPM_PER_RAD_S
        if abs(rpm) > max_rpm and target * rpm > 0.0:
            target = 0.0
    change = (target - current) * -math.expm1(-dt / tau) if tau > 0.0 else target - current
    if slew > 0.0:
        max_change = slew * dt
        change = min(max(change, -max_change), max_change)
    return current + change


@numba.njit(inline='always', **_JIT)
def _epos2_update(dev, dp, ints, dt, dt_ns, theta, theta_dot):
    """Epos2Model.update: current loop, sample latch; returns the flywheel torque [N·m]."""
    target = dev[D_SETPOINT] if dev[D_ENABLED] != 0.0 else 0.0
    gear = dp[E_GEAR]
    dev[D_CURRENT] = _current_loop(
        target, dev[D_CURRENT], dp[E_TAU], dp[E_SLEW], dp[E_MAX_RPM], gear, theta_dot, dt
    )
    ints[I_TIME_NS] += dt_ns
    period_ns = np.int64(dp[E_SAMPLE_PERIOD_NS])
    cpr = np.int64(dp[E_CPR])
    size = np.int64(dp[E_WINDOW]) + 1
    while (ints[I_SAMPLES] + 1) * period_ns <= ints[I_TIME_NS]:
        ints[I_SAMPLES] += 1
        counts = np.int64(math.floor(theta * gear * cpr / (2.0 * math.pi)))
        # deque(maxlen=window+1).append
        length = ints[I_RING_LEN]
        head = ints[I_RING_HEAD]
        if length < size:
            ints[I_RING + (head + length) % size] = counts
            length += 1
            ints[I_RING_LEN] = length
        else:
            ints[I_RING + head] = counts
            head = (head + 1) % size
            ints[I_RING_HEAD] = head
        span = length - 1
        if span > 0:
            oldest = ints[I_RING + head]
            rev_per_s = (counts - oldest) / (cpr * span * dp[E_SAMPLE_PERIOD])
            velocity_rpm = np.int64(np.rint(rev_per_s * 60.0))
        else:
            velocity_rpm = 0
        current = dev[D_CURRENT]
        dev[D_SAMPLE_CURRENT] = current
        ints[I_FB_COUNTS] = counts
        ints[I_FB_RPM] = velocity_rpm
        ints[I_FB_CURRENT] = np.int64(np.rint(current))
        ints[I_FB_STATUS] = np.int64(
            dp[E_STATUS_ON] if dev[D_ENABLED] != 0.0 else dp[E_STATUS_OFF]
        )
    return dev[D_CURRENT] * 1e-3 * dp[E_TORQUE_CONSTANT] * gear


@numba.njit(inline='always', **_JIT)
def _servo_update(dev, dp, ints, dt):
    """ServoModel.update: frame wait for a new pulse, rate-limited horn, blocking flag."""
    remaining = dt
    frame = dp[S_FRAME]
    while remaining > 0.0:
        chunk = remaining
        if frame > 0.0:
            to_frame = (ints[I_FRAMES] + 1) * frame - dev[D_SERVO_TIME]
            if to_frame <= 1e-12:
                ints[I_FRAMES] += 1
                if not math.isnan(dev[D_PENDING]):
                    dev[D_PULSE] = dev[D_PENDING]
                    dev[D_PENDING] = math.nan
                continue
            chunk = min(remaining, to_frame)
        pulse = min(max(dev[D_PULSE], dp[S_PULSE_MIN]), dp[S_PULSE_MAX])
        target = (pulse - dp[S_PULSE_MIN]) * dp[S_DEG_PER_US]
        step = dp[S_SPEED] * chunk
        angle = dev[D_ANGLE]
        delta = target - angle
        dev[D_ANGLE] = target if abs(delta) <= step else angle + math.copysign(step, delta)
        dev[D_SERVO_TIME] += chunk
        remaining -= chunk
    progress = (dev[D_ANGLE] - dp[S_RELEASE_ANGLE]) / (dp[S_ENGAGE_ANGLE] - dp[S_RELEASE_ANGLE])
    if progress >= 1.0 - 1e-9:
        dev[D_SERVO_BLOCKING] = 1.0
    elif progress <= 1e-9:
        dev[D_SERVO_BLOCKING] = 0.0


@numba.njit(inline='always', **_JIT)
def _snapshot(S, pp, dev, in_contact):
    o = D_OUT
    dev[o + 0] = S[X, 0]
    dev[o + 1] = S[Y, 0]
    dev[o + 2] = S[PHI, 0]
    dev[o + 3] = S[XD, 0]
    dev[o + 4] = S[YD, 0]
    dev[o + 5] = S[PHID, 0]
    dev[o + 6] = S[TH, 0]
    dev[o + 7] = S[THD, 0]
    dev[o + 8] = 1.0 if in_contact else 0.0
    dev[o + 9] = dev[D_ACC_NORMAL]
    dev[o + 10] = dev[D_ACC_TANGENTIAL]
    dev[o + 11] = dev[D_ACC_LOCKED]
    xd, yd, phid, thd = S[XD, 0], S[YD, 0], S[PHID, 0], S[THD, 0]
    omega_R = phid + thd
    m, I_S, I_R, g, y_rest = pp[14], pp[15], pp[13], pp[16], pp[17]
    dev[o + 12] = (
        0.5 * m * (xd * xd + yd * yd)
        + 0.5 * I_S * phid * phid
        + 0.5 * I_R * omega_R * omega_R
        + m * g * (S[Y, 0] - y_rest)
    )


@numba.njit(**_JIT)
def snapshot(S, pp, dev, in_contact):
    """Fill the state snapshot of dev (after a reset or a state change)."""
    _snapshot(S, pp, dev, in_contact)


@numba.njit(**_JIT)
def hardware_period(S, pp, dev, dp, ints, steps):
    """One control period of robot 0 of S with the device models (see _hardware_period)."""
    if pp[PP_SHAPE] == SHAPE_ELLIPSE:
        return _hardware_period(S, pp, dev, dp, ints, steps, True)
    return _hardware_period(S, pp, dev, dp, ints, steps, False)


@numba.njit(inline='always', **_JIT)
def _hardware_period(S, pp, dev, dp, ints, steps, ellipse):
    """One control period of robot 0 of S: per physics step the EPOS2 update (θ, θ̇ before the
    step), the servo update, then the physics step with the brake level the servo gives.

    Accumulates the impulses and the lock into dev, writes the snapshot, and returns the
    number of solver fallbacks. Same order as SimulatedHardware with backend 'numpy'.
    """
    P = _params(pp)
    h = P[0]
    dt_ns = np.int64(dp[E_DT_NS])
    expected = ints[I_SAMPLES] + 1
    s = _load(S, 0)
    fallbacks = 0
    ln = 0.0
    for _ in range(steps):
        torque = _epos2_update(dev, dp, ints, h, dt_ns, s[3], s[7])
        _servo_update(dev, dp, ints, h)
        if dp[S_SERVO_PHYSICS] != 0.0:
            brake = (dev[D_PULSE] > dp[S_MIDPOINT]) == (dp[S_ENGAGE_SIDE] != 0.0)
        else:
            brake = dev[D_SERVO_BLOCKING] != 0.0
        s, ln, lt, lock, _lock_impulse, fb = _step(s, P, torque, brake, ellipse)
        fallbacks += fb
        dev[D_ACC_NORMAL] += ln
        dev[D_ACC_TANGENTIAL] += lt
        if lock:
            dev[D_ACC_LOCKED] = 1.0
    _store(S, 0, s)
    if ints[I_SAMPLES] < expected:
        # the model's clock ran a hair behind the period boundary: latch now
        _epos2_update(dev, dp, ints, 1e-9, np.int64(1), s[3], s[7])
    _snapshot(S, pp, dev, ln > 0.0)
    return fallbacks


# -- system identification: recorded hops re-simulated from their initial states ---------------

# device parameters of `shoot_segments` (one column per parameter set)
(
    G_TORQUE_PER_MA,  # flywheel torque per mA of motor current [N·m/mA]: k_T · gear / 1000
    G_TAU,  # current-loop time constant [s] (0: none)
    G_SLEW,  # current slew limit [mA/s] (<= 0: none)
    G_MAX_RPM,  # motor speed limit [rpm] (<= 0: none)
    G_GEAR,  # motor turns per flywheel turn (for the speed limit)
) = range(5)
N_SEGMENT_DEV = 5

# per-robot diagnostics of `shoot_segments`
OUT_FRICTION_DEMAND, OUT_SLIP_STEPS, OUT_FALLBACKS = range(3)
N_SEGMENT_INFO = 3


@numba.njit(**_JIT)
def shoot_segments(
    S,
    pp_sets,
    dev_sets,
    pset,
    seg,
    latency,
    lock_shift,
    touch_delay,
    r0,
    r1,
    steps_per_period,
    seg_steps,
    seg_current,
    sp_off,
    setpoint,
    lock_off,
    lock_t,
    pose_off,
    pose_t,
    enc_off,
    enc_step,
    out_pose_off,
    out_pose,
    out_enc_off,
    out_enc,
    info,
):
    """Re-simulate recorded segments (one per robot) from their initial states (see _shoot)."""
    if pp_sets[PP_SHAPE, 0] == SHAPE_ELLIPSE:
        _shoot(
            S, pp_sets, dev_sets, pset, seg, latency, lock_shift, touch_delay, r0, r1,
            steps_per_period, seg_steps,
            seg_current, sp_off, setpoint, lock_off, lock_t, pose_off, pose_t, enc_off,
            enc_step, out_pose_off, out_pose, out_enc_off, out_enc, info, True,
        )  # fmt: skip
    else:
        _shoot(
            S, pp_sets, dev_sets, pset, seg, latency, lock_shift, touch_delay, r0, r1,
            steps_per_period, seg_steps,
            seg_current, sp_off, setpoint, lock_off, lock_t, pose_off, pose_t, enc_off,
            enc_step, out_pose_off, out_pose, out_enc_off, out_enc, info, False,
        )  # fmt: skip


@numba.njit(inline='always', **_JIT)
def _gap_closed_at(s, P, h, ellipse):
    """When the gap closes, seen from the start of a free piece of h [s]: a time in [0, h)
    (linear in the gap over the piece), a time <= 0 when it is closed already (back along
    the closing speed), -inf when closed and not closing, inf when it stays open."""
    a, R, A2, B2 = P[11], P[12], P[14], P[15]
    g_over_h = P[6] / P[0]
    sx0, sy0 = _support(s[PHI], a, R, A2, B2, ellipse)
    g0 = s[Y] + sy0
    if g0 <= 0.0:
        closing = s[YD] + sx0 * s[PHID]  # the contact's normal speed
        return -g0 / closing if closing < 0.0 else -math.inf
    y1 = s[Y] + h * (s[YD] - h * g_over_h)
    _sx1, sy1 = _support(s[PHI] + h * s[PHID], a, R, A2, B2, ellipse)
    g1 = y1 + sy1
    if g1 > 0.0:
        return math.inf
    return h * g0 / (g0 - g1)


@numba.njit(inline='always', **_JIT)
def _shoot(
    S, pp_sets, dev_sets, pset, seg, latency, lock_shift, touch_delay, r0, r1,
    steps_per_period, seg_steps, seg_current, sp_off, setpoint, lock_off, lock_t, pose_off,
    pose_t, enc_off, enc_step, out_pose_off, out_pose, out_enc_off, out_enc, info, ellipse,
):  # fmt: skip
    """Robots r0..r1-1 of S each re-run one recorded segment: the multiple-shooting model of
    robbit_analysis.identify, the sim's own physics (`_step_h`) and EPOS2 current loop
    (`_current_loop`) driven by what the robot recorded instead of by the controller.

    Robot r runs segment seg[r] with physics parameters pp_sets[:, pset[r]] (`physics_vector`
    columns) and device parameters dev_sets[:, pset[r]] (G_* rows), from its state S[:, r]
    and the motor current seg_current[k] [mA] at the segment's start (t = 0):
    - the current follows setpoint[sp_off[k] + p] [mA] in period p (steps_per_period steps);
    - the flywheel locks at each lock_t[lock_off[k]:lock_off[k+1]] + lock_shift[r] [s] (the
      ideal brake);
    - out_pose[:, out_pose_off[r] + i] = (x, y, φ) at pose_t[pose_off[k] + i] − latency[r]
      (pose times sorted; positions linear within a step, as the stepper moves them; before
      t = 0 extrapolated with the initial velocity);
    - out_enc[out_enc_off[r] + i] = θ at the start of step enc_step[enc_off[k] + i], where the
      EPOS2 model latches the encoder.

    The sim acts on events at the start of a step: it locks the flywheel for the whole step
    the plate closes in, and a contact found closed at a step's start acts from it, 0-1 steps
    after the gap closed (½ step on average). A least-squares fit needs a trajectory that
    moves smoothly with the lock instant and the state, so here a step is cut into pieces at
    the events: the flywheel is held for one step's length from the lock instant, and a
    contact acts from a delay after its gap closed (found within a free piece, or back along
    the closing speed when a piece starts closed) until it lets go: touch_delay[r] for the
    segment's first touchdown (the fit's own parameter, in [0, dt]: where in its step the
    sim's touchdown fell), half a step for any later one. A touchdown moved by a whole 0.2 ms
    step would change the pose residuals by more than the mocap noise.

    info[:, r]: largest |Λ_t|/Λ_n of the contact pieces (the friction the motion needed),
    pieces that slid (|Λ_t| = μ Λ_n), solver fallbacks. S[:, r] ends as the final state.
    """
    for r in range(r0, r1):
        k = seg[r]
        col = pset[r]
        P = _params(pp_sets[:, col])
        h = P[0]
        mu = P[7]
        g_over_h = P[6] / h
        torque_per_ma = dev_sets[G_TORQUE_PER_MA, col]
        tau = dev_sets[G_TAU, col]
        slew = dev_sets[G_SLEW, col]
        max_rpm = dev_sets[G_MAX_RPM, col]
        gear = dev_sets[G_GEAR, col]
        lat = latency[r]
        s = _load(S, r)
        current = seg_current[k]
        p_i, p_end = pose_off[k], pose_off[k + 1]
        o = out_pose_off[r]
        # poses before the segment's start: back along the initial velocity
        while p_i < p_end and pose_t[p_i] - lat <= 0.0:
            dt_back = pose_t[p_i] - lat
            out_pose[0, o] = s[X] + dt_back * s[XD]
            out_pose[1, o] = s[Y] + dt_back * s[YD]
            out_pose[2, o] = s[PHI] + dt_back * s[PHID]
            p_i += 1
            o += 1
        e_i, e_end = enc_off[k], enc_off[k + 1]
        oe = out_enc_off[r]
        l_i, l_end = lock_off[k], lock_off[k + 1]
        shift = lock_shift[r]
        lock_at = lock_t[l_i] + shift if l_i < l_end else math.inf
        held_until = -math.inf  # the flywheel is held locked until then [s]
        contact_at = math.inf  # a closed gap starts acting then [s]
        delay = touch_delay[r]  # of the first touchdown from the air
        demand = 0.0
        slips = 0
        fallbacks = 0
        sp_base = sp_off[k]
        for j in range(seg_steps[k]):
            while e_i < e_end and enc_step[e_i] == j:
                out_enc[oe] = s[TH]
                e_i += 1
                oe += 1
            t0 = j * h
            t1 = t0 + h
            current = _current_loop(
                setpoint[sp_base + j // steps_per_period],
                current,
                tau,
                slew,
                max_rpm,
                gear,
                s[THD],
                h,
            )
            torque = current * torque_per_ma
            x0, y0, phi0 = s[X], s[Y], s[PHI]
            t = t0
            for _piece in range(8):
                if t1 - t <= 1e-12:
                    break
                held = t < held_until
                # the piece ends at the next event of this step
                end = t1
                if lock_at < end:
                    end = max(lock_at, t)
                if held and held_until < end:
                    end = held_until
                if contact_at > t and contact_at < end:
                    end = contact_at
                if not held and lock_at <= t:  # the lock instant: hold from here
                    held_until = lock_at + h
                    l_i += 1
                    lock_at = lock_t[l_i] + shift if l_i < l_end else math.inf
                    continue
                piece = end - t
                if contact_at == math.inf:
                    closes = _gap_closed_at(s, P, piece, ellipse)
                    if closes < math.inf:
                        if closes >= 0.0:  # from the air: a touchdown
                            contact_at = t + closes + delay
                            delay = 0.5 * h
                        else:
                            contact_at = t + closes + 0.5 * h
                if contact_at > t:
                    contact = -1  # the gap closed less than half a step ago (or is open)
                    if contact_at < end:
                        end = contact_at
                        piece = end - t
                else:
                    contact = 1
                if held:
                    s = (s[0], s[1], s[2], s[3], s[4], s[5], s[6], s[7], 0.0, s[9], s[10], s[11])
                s, ln, lt, _lk, _li, fb = _step_h(
                    s, P, torque, held, ellipse, piece, piece * g_over_h, contact
                )
                fallbacks += fb
                t = end
                if ln > 0.0:
                    ratio = abs(lt) / ln
                    demand = max(demand, ratio)
                    if ratio >= mu * (1.0 - 1e-9):
                        slips += 1
                elif contact > 0:
                    contact_at = math.inf  # the contact let go (take-off)
            while p_i < p_end and pose_t[p_i] - lat <= t1:
                w = (pose_t[p_i] - lat - t0) / h
                out_pose[0, o] = x0 + w * (s[X] - x0)
                out_pose[1, o] = y0 + w * (s[Y] - y0)
                out_pose[2, o] = phi0 + w * (s[PHI] - phi0)
                p_i += 1
                o += 1
        # poses past the end (a segment simulated too short): along the final velocity
        t_end = seg_steps[k] * h
        while p_i < p_end:
            dt_on = pose_t[p_i] - lat - t_end
            out_pose[0, o] = s[X] + dt_on * s[XD]
            out_pose[1, o] = s[Y] + dt_on * s[YD]
            out_pose[2, o] = s[PHI] + dt_on * s[PHID]
            p_i += 1
            o += 1
        while e_i < e_end:
            out_enc[oe] = s[TH]
            e_i += 1
            oe += 1
        _store(S, r, s)
        info[OUT_FRICTION_DEMAND, r] = demand
        info[OUT_SLIP_STEPS, r] = slips
        info[OUT_FALLBACKS, r] = fallbacks
