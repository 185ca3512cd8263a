"""Compiled (numba) kernels of the return map and the fixed-point solver.

The numpy code in return_map.py / fixed_points.py is the reference (backend='numpy'); these
kernels do the same arithmetic per cell, in the same order, so the two agree to round-off
(test_theory_compiled.py checks it on the theory tests' states and on random inputs).

One implementation for 1 and N cells: `_cycle` evaluates one hop cycle of one cell on
scalars (take-off, flight with the first touchdown root, impact, torque hold-off, the
torque-on stance with RK4 and the event located by Newton on the partial step), and every
kernel loops over its cells inside compiled code. The fixed-point search of one cell
(`_solve_cell`: energy-balance torque, impulse scan, Illinois regula falsi, damped Newton on
the full map) runs `_cycle` many times without leaving compiled code.

Foot shape: the disc's closed forms (eqs 10, 15), or for an ellipse (MapParams.shape) the
shape's contact function and radius of curvature as in return_map.py, chosen per evaluation by
the parameter vector's P_ELLIPSE flag (a branch the processor predicts: the disc's arithmetic is
unchanged).

Kernels share robbit_sim's compiled-code settings: cache=True (the cache directory is chosen
by robbit_sim.physics._jit, so a read-only install caches to $XDG_CACHE_HOME/robbit/numba)
and nogil=True, so a grid splits over threads. Units SI (rad, rad/s, N*m, N*m*s, s, m).
"""

from __future__ import annotations

import math
import os

import numpy as np

from robbit_sim.physics import _jit

_jit.configure(os.path.dirname(os.path.abspath(__file__)))

import numba  # noqa: E402  (after the cache directory is chosen)

_JIT = dict(cache=True, nogil=True, error_model='numpy')

# flags (as return_map.py)
NO_TAKEOFF = 1
BRAKE_IN_FLIGHT = 2
IMPACT_PULLS = 4
IMPACT_SLIPS = 8
STANCE_PULLS = 16
STANCE_SLIPS = 32
NO_BRAKE = 64
INVALID_INPUT = 128
FATAL = NO_TAKEOFF | BRAKE_IN_FLIGHT | IMPACT_PULLS | NO_BRAKE | INVALID_INPUT

# event that ends the torque-on stance
MODE_IMPULSE = 0  # return_map: the transferred impulse reaches the limit
MODE_ANGLE = 1  # angle_section_map: phi comes back down to phi0
MODE_HOLD = 2  # stop at the end of the torque hold-off (energy_torque)

# rows of the per-cell output
(
    O_PHI,
    O_PHI_DOT,
    O_FLAGS,
    O_FLIGHT,
    O_STANCE,
    O_PERIOD,
    O_DISTANCE,
    O_TD_PHI,
    O_TD_W_MINUS,
    O_TD_W_PLUS,
    O_IMPACT_N,
    O_IMPACT_T,
    O_MIN_NORMAL,
    O_MAX_RATIO,
    O_OMEGA_TD,
    O_IMPULSE,  # angle section: impulse the flywheel would transfer at the return to phi0
    O_PHI_HOLD,
    O_W_HOLD,
    # internal: the cell's state and constants at the start of the torque-on stance
    O_S_HOLD,
    O_C_HOLD,
    O_FLY,
    O_TORQUE,
    O_DZETA,
    O_TARGET,
    O_HOLD_LEFT,
    O_VX0,
) = range(26)
N_OUT = 26

# parameter vector
(
    P_A,
    P_R,
    P_M,
    P_IS,
    P_IR,
    P_G,
    P_MU,
    P_HOLD,
    P_GATING_HOLD,
    P_STEP,
    P_MAX_STEPS,
    P_SAMPLES,
    P_K,
    P_JA,  # m (R^2 + a^2) + I_S
    P_JB,  # 2 m R a
    P_MGA,  # m g a
    P_MAR,  # m a R
    P_TSCALE,  # flywheel torque per unit of the map's torque (torque_reference)
    P_ELLIPSE,  # 1: the foot is the ellipse of the next entries, 0: the disc
    P_A2,  # A^2, semi-axis along the body x axis squared
    P_B2,  # B^2
    P_REST,  # rest height of the CoM (B - a)
    P_LOWEST,  # max of sigma_y (a - min(A, B))
) = range(23)
N_PARAMS = 23

# Gauss-Legendre rule of the ellipse's rolling distance (as robbit_sim.physics.shape)
from robbit_sim.physics.shape import (  # noqa: E402
    GAUSS_NODES,
    GAUSS_WEIGHTS,
    gauss_panel_count,
    gauss_panel_length,
)


def map_vector(p) -> np.ndarray:
    """Parameter vector of the kernels from MapParams (constants grouped as numpy does)."""
    m, a, r = p.mass, p.eccentricity, p.radius
    foot = p.foot
    A, B = foot.semi_axes
    ellipse = p.ellipse
    return np.array(
        [
            a,
            r,
            m,
            p.body_inertia,
            p.flywheel_inertia,
            p.gravity,
            p.friction,
            p.hold_time,
            1.0 if p.torque_gating == 'hold' else 0.0,
            p.step,
            float(math.ceil(p.max_stance_time / p.step)),
            float(p.flight_samples),
            p.impulse_gain,
            m * (r**2 + a**2) + p.body_inertia,
            2.0 * m * r * a,
            m * p.gravity * a,
            m * a * r,
            p.torque_scale,
            1.0 if ellipse else 0.0,
            A * A,
            B * B,
            foot.rest_height(),
            foot.lowest_support_y(),
        ]
    )


@numba.njit(inline='always', **_JIT)
def _ellipse_sigma(s, c, pp):
    """(sigma_x, sigma_y, rho, J_C) of the ellipse at sin(phi) = s, cos(phi) = c."""
    a, A2, B2 = pp[P_A], pp[P_A2], pp[P_B2]
    k = math.sqrt(A2 * (s * s) + B2 * (c * c))
    sx = -a * s + (B2 - A2) * s * c / k
    sy = a * c - k
    rho = A2 * B2 / (k * k * k)
    return sx, sy, rho, pp[P_M] * (sx * sx + sy * sy) + pp[P_IS]


@numba.njit(inline='always', **_JIT)
def _acc(s, c, w, torque, pp):
    """stance_acceleration (eq 15) at sin(phi) = s, cos(phi) = c."""
    if pp[P_ELLIPSE] != 0.0:
        sx, _sy, rho, j = _ellipse_sigma(s, c, pp)
        m = pp[P_M]
        return -(torque - m * pp[P_G] * sx - m * sx * rho * (w * w)) / j
    return -(torque + pp[P_MGA] * s + pp[P_MAR] * (w * w) * s) / (pp[P_JA] - pp[P_JB] * c)


_S3, _S5, _S7, _S9 = (-1.0 / 6.0, 1.0 / 120.0, -1.0 / 5040.0, 1.0 / 362880.0)
_C2, _C4, _C6, _C8, _C10 = (-0.5, 1.0 / 24.0, -1.0 / 720.0, 1.0 / 40320.0, -1.0 / 3628800.0)


@numba.njit(inline='always', **_JIT)
def _shifted(s, c, phi, d):
    """(sin, cos) of phi = phi_base + d from s, c of phi_base, for the RK4 stage angles.

    |d| <= 0.1 (one step's turn; always in stance): angle addition with sin d and cos d - 1
    by their Taylor series (to d^5 and d^6 for |d| <= 0.01, else to d^9 and d^10; truncation
    < 3e-17 relative), so a stage costs no libm call; the result differs from sin(phi),
    cos(phi) by about an ulp. Else libm.
    """
    z = d * d
    if abs(d) <= 0.01:
        # short series (truncation < 2e-18 relative): a shorter dependency chain per stage
        sd = d * (1.0 + z * (_S3 + z * _S5))
        cm1 = z * (_C2 + z * (_C4 + z * _C6))
    elif abs(d) <= 0.1:
        # Taylor coefficients as products (a division in this chain would cost its latency)
        sd = d * (1.0 + z * (_S3 + z * (_S5 + z * (_S7 + z * _S9))))
        cm1 = z * (_C2 + z * (_C4 + z * (_C6 + z * (_C8 + z * _C10))))
    else:
        return math.sin(phi), math.cos(phi)
    return s + (s * cm1 + c * sd), c + (c * cm1 - s * sd)


@numba.njit(inline='always', **_JIT)
def _rk4(phi, w, s, c, torque, h, pp, k1w):
    """One RK4 step of eq 15 from phi (sin s, cos c) with k1 = k1w; the new (phi, phi_dot)."""
    k2p = w + 0.5 * h * k1w
    p2 = phi + 0.5 * h * w
    s2, c2 = _shifted(s, c, p2, p2 - phi)
    k2w = _acc(s2, c2, k2p, torque, pp)
    k3p = w + 0.5 * h * k2w
    p3 = phi + 0.5 * h * k2p
    s3, c3 = _shifted(s, c, p3, p3 - phi)
    k3w = _acc(s3, c3, k3p, torque, pp)
    k4p = w + h * k3w
    p4 = phi + h * k3p
    s4, c4 = _shifted(s, c, p4, p4 - phi)
    k4w = _acc(s4, c4, k4p, torque, pp)
    return (
        phi + h / 6.0 * (w + 2.0 * k2p + 2.0 * k3p + k4p),
        w + h / 6.0 * (k1w + 2.0 * k2w + 2.0 * k3w + k4w),
    )


@numba.njit(inline='always', **_JIT)
def _force(s, c, w, acc, pp):
    """contact_force at sin(phi) = s, cos(phi) = c -> (normal [N], friction ratio)."""
    a, r, m = pp[P_A], pp[P_R], pp[P_M]
    if pp[P_ELLIPSE] != 0.0:
        sx, sy, rho, _j = _ellipse_sigma(s, c, pp)
        x_ddot = sy * acc + sx * (w * w)
        y_ddot = -sx * acc + (rho + sy) * (w * w)
    else:
        x_ddot = acc * (a * c - r) - a * s * (w * w)
        y_ddot = a * s * acc + a * c * (w * w)
    tangential, normal = m * x_ddot, m * (y_ddot + pp[P_G])
    ratio = abs(tangential) / normal if normal > 0.0 else math.inf
    return normal, ratio


@numba.njit(inline='always', **_JIT)
def _clip_step(x, h):
    """np.clip(np.nan_to_num(x), 0, h)."""
    if math.isnan(x):
        return 0.0
    return min(max(x, 0.0), h)


@numba.njit(inline='always', **_JIT)
def _event(mode, tau, phi, w, acc, fly, charge_rate, dz, target, k):
    if mode == MODE_IMPULSE:
        return k * (fly + charge_rate * tau - w) - dz, k * (charge_rate - acc)
    return target - phi, -w


@numba.njit(**_JIT)
def _touchdown_time(phi0, rate0, alpha, t_on, y0, vy0, pp):
    """First root t > 0 of the flight gap (eq 12): sample bracket, safeguarded Newton."""
    g, a, r = pp[P_G], pp[P_A], pp[P_R]
    ellipse = pp[P_ELLIPSE] != 0.0
    top = y0 + pp[P_LOWEST] if ellipse else y0 + a - r
    t_max = (vy0 + math.sqrt(vy0 * vy0 + 2.0 * g * max(top, 0.0))) / g
    t_max = max(t_max, 1e-9)
    n = int(pp[P_SAMPLES])
    lo = 0.0
    hi = t_max * (n / n)
    prev = 0.0
    # The foot term (a cos(phi) - R, or sigma_y) is never below -reach: while the CoM's
    # parabola alone keeps the gap above that with a margin, a sample is positive without its
    # libm call. The bracket (first sample with gap <= 0) is the same as sampling all of them.
    reach = a + math.sqrt(max(pp[P_A2], pp[P_B2])) + 1e-9 if ellipse else a + r + 1e-9
    for i in range(1, n + 1):
        ts = t_max * (i / n)
        if y0 + vy0 * ts - 0.5 * g * (ts * ts) > reach and i < n:
            prev = ts
            continue
        late = max(ts - t_on, 0.0)
        ph = phi0 + rate0 * ts + 0.5 * alpha * (late * late)
        if ellipse:
            gap = y0 + vy0 * ts - 0.5 * g * (ts * ts)
            gap = gap + _ellipse_sigma(math.sin(ph), math.cos(ph), pp)[1]
        else:
            gap = y0 + vy0 * ts - 0.5 * g * (ts * ts) + a * math.cos(ph) - r
        if gap <= 0.0 or i == n:
            hi = ts
            lo = prev if i > 1 else 0.0
            break
        prev = ts
    t = hi
    for _ in range(40):
        late = max(t - t_on, 0.0)
        ph = phi0 + rate0 * t + 0.5 * alpha * (late * late)
        rate = rate0 + alpha * late
        if ellipse:
            sx, sy, _rho, _j = _ellipse_sigma(math.sin(ph), math.cos(ph), pp)
            f = y0 + vy0 * t - 0.5 * g * (t * t) + sy
            df = vy0 - g * t + sx * rate
        else:
            f = y0 + vy0 * t - 0.5 * g * (t * t) + a * math.cos(ph) - r
            df = vy0 - g * t - a * math.sin(ph) * rate
        if f > 0.0:
            lo = t
        else:
            hi = t
        newton = t - f / df
        if newton == t:
            break  # a root to the last bit (f = 0, or a step below t's resolution)
        if newton > lo and newton < hi and math.isfinite(newton):
            t_new = newton
        else:
            t_new = 0.5 * (lo + hi)
        done = abs(t_new - t) <= 1e-15 + 1e-13 * t
        t = t_new
        if done:
            break
    return t


@numba.njit(**_JIT)
def _prestance(phi0, w0, torque, dzeta, pp, mode, out, j):
    """Steps 1-3 and the torque hold-off of cell j; the state at the start of the torque-on
    stance and the cell's constants go into out[:, j]. Returns True if that stance is to run.
    """
    a, r, m = pp[P_A], pp[P_R], pp[P_M]
    i_s, i_r, k, g = pp[P_IS], pp[P_IR], pp[P_K], pp[P_G]
    hold_gating = pp[P_GATING_HOLD] != 0.0
    flags = 0
    if not (
        math.isfinite(phi0)
        and math.isfinite(w0)
        and math.isfinite(torque)
        and math.isfinite(dzeta)
        and torque > 0.0
        and dzeta > 0.0
    ):
        flags |= INVALID_INPUT
        phi0, w0, torque, dzeta = -0.5, -1.0, 0.1, 0.05
    # from here on the flywheel's torque (the input is on torque_reference's side)
    torque = torque * pp[P_TSCALE]

    # 1. take-off (eqs 9, 11)
    ellipse = pp[P_ELLIPSE] != 0.0
    s0, c0 = math.sin(phi0), math.cos(phi0)
    w_up = w0 + dzeta / i_s
    if ellipse:
        sx0, sy0, _rho, _j = _ellipse_sigma(s0, c0, pp)
        vx0 = w0 * sy0
        vy0 = -sx0 * w0
        y0 = -sy0
        gap_rate = vy0 + sx0 * w_up
    else:
        vx0 = w0 * (a * c0 - r)
        vy0 = a * s0 * w0
        y0 = r - a * c0
        gap_rate = vy0 - a * s0 * w_up
    if not (gap_rate > 0.0):
        flags |= NO_TAKEOFF

    # 2. flight (eqs 12-14)
    if hold_gating:
        t_on = pp[P_HOLD]
        alpha = -torque / i_s
    else:
        t_on = 1e9
        alpha = 0.0
    t_f = _touchdown_time(phi0, w_up, alpha, t_on, y0, vy0, pp)
    late = max(t_f - t_on, 0.0)
    phi_td = phi0 + w_up * t_f + 0.5 * alpha * (late * late)
    w_td_minus = w_up + alpha * late
    vx_td, vy_td = vx0, vy0 - g * t_f
    flywheel_rate = w_up + torque / i_r * max(t_f - t_on, 0.0)
    omega_td = flywheel_rate - w_td_minus
    if k * omega_td >= dzeta:
        flags |= BRAKE_IN_FLIGHT

    # 3. touchdown (eq 5, epsilon = 0, no slip)
    s_td, c_td = math.sin(phi_td), math.cos(phi_td)
    if ellipse:
        sx_td, sy_td, _rho, j_td = _ellipse_sigma(s_td, c_td, pp)
        w_td = (i_s * w_td_minus + m * (sy_td * vx_td - sx_td * vy_td)) / j_td
        vx_plus = w_td * sy_td
        vy_plus = -sx_td * w_td
    else:
        j_td = pp[P_JA] - pp[P_JB] * c_td
        w_td = (i_s * w_td_minus + m * (a * s_td * vy_td - (r - a * c_td) * vx_td)) / j_td
        vx_plus = w_td * (a * c_td - r)
        vy_plus = a * s_td * w_td
    impact_n = m * (vy_plus - vy_td)
    impact_t = m * (vx_plus - vx_td)
    if not (impact_n > 0.0):
        flags |= IMPACT_PULLS
    if abs(impact_t) > pp[P_MU] * max(impact_n, 0.0):
        flags |= IMPACT_SLIPS

    # 4a. stance, rest of the torque hold-off (torque 0)
    hold_left = max(t_on - t_f, 0.0) if hold_gating else 0.0
    live = (flags & FATAL) == 0
    min_normal = math.inf
    max_ratio = 0.0
    phi, w, s, c = phi_td, w_td, s_td, c_td
    if live:
        normal, ratio = _force(s, c, w, _acc(s, c, w, 0.0 if hold_left > 0 else torque, pp), pp)
        min_normal = min(min_normal, normal)
        max_ratio = max(max_ratio, ratio)
    n_hold = math.ceil(hold_left / pp[P_STEP])
    if n_hold > 0:
        h1 = hold_left / n_hold
        acc0 = _acc(s, c, w, 0.0, pp)
        for _ in range(n_hold):
            phi, w = _rk4(phi, w, s, c, 0.0, h1, pp, acc0)
            s, c = math.sin(phi), math.cos(phi)
            acc0 = _acc(s, c, w, 0.0, pp)
            if live:
                normal, ratio = _force(s, c, w, acc0, pp)
                min_normal = min(min_normal, normal)
                max_ratio = max(max_ratio, ratio)
    phi_hold, w_hold = phi, w

    target = phi0
    if mode == MODE_ANGLE and live and phi_hold <= target:
        # already past phi0 when the torque comes on
        flags |= NO_BRAKE
        live = False
    out[O_FLAGS, j] = flags
    out[O_FLIGHT, j] = t_f
    out[O_TD_PHI, j] = phi_td
    out[O_TD_W_MINUS, j] = w_td_minus
    out[O_TD_W_PLUS, j] = w_td
    out[O_IMPACT_N, j] = impact_n
    out[O_IMPACT_T, j] = impact_t
    out[O_MIN_NORMAL, j] = min_normal
    out[O_MAX_RATIO, j] = max_ratio
    out[O_OMEGA_TD, j] = omega_td
    out[O_PHI_HOLD, j] = phi_hold
    out[O_W_HOLD, j] = w_hold
    out[O_S_HOLD, j] = s
    out[O_C_HOLD, j] = c
    out[O_FLY, j] = flywheel_rate
    out[O_TORQUE, j] = torque
    out[O_DZETA, j] = dzeta
    out[O_TARGET, j] = target
    out[O_HOLD_LEFT, j] = hold_left
    out[O_VX0, j] = vx0
    return mode != MODE_HOLD and live


_gauss_panel_count = numba.njit(**_JIT)(gauss_panel_count)
_gauss_panel_length = numba.njit(**_JIT)(gauss_panel_length)


@numba.njit(**_JIT)
def _ellipse_roll(phi_start, phi_end, pp):
    """Ellipse.roll_distance: a (sin phi_end - sin phi_start) - integral of k dphi [m], on
    the same Gauss panels (shape.gauss_panel_length, shape.gauss_panel_count)."""
    A2, B2 = pp[P_A2], pp[P_B2]
    length = _gauss_panel_length(math.sqrt(A2), math.sqrt(B2))
    panels = int(_gauss_panel_count(phi_end - phi_start, length))
    half = (phi_end - phi_start) / (2 * panels)
    total = 0.0
    for j in range(panels):
        mid = phi_start + (2 * j + 1) * half
        part = 0.0
        for i in range(GAUSS_NODES.size):
            ph = mid + half * GAUSS_NODES[i]
            s, c = math.sin(ph), math.cos(ph)
            part += math.sqrt(A2 * (s * s) + B2 * (c * c)) * GAUSS_WEIGHTS[i]
        total += part
    return pp[P_A] * (math.sin(phi_end) - math.sin(phi_start)) - half * total


@numba.njit(**_JIT)
def _end(out, j, pp, mode, reached, ph0, ww0, t0, s0, c0, acc_start, min_normal, max_ratio):
    """Newton on the length of the last partial step (if the event was reached from the step
    at ph0, ww0, t0) and the cycle's figures into out[:, j]. Returns the flags."""
    a, r, k = pp[P_A], pp[P_R], pp[P_K]
    flags = int(out[O_FLAGS, j])
    torque, fly, dzeta, target = out[O_TORQUE, j], out[O_FLY, j], out[O_DZETA, j], out[O_TARGET, j]
    charge_rate = torque / pp[P_IR]
    phi_e, w_e = out[O_PHI_HOLD, j], out[O_W_HOLD, j]
    tau_end = 0.0
    if reached:
        h = pp[P_STEP]
        value, rate = _event(mode, t0, ph0, ww0, acc_start, fly, charge_rate, dzeta, target, k)
        sl = _clip_step(-value / rate, h)
        for _ in range(8):
            ph_e, ww_e = _rk4(ph0, ww0, s0, c0, torque, sl, pp, acc_start)
            s_e, c_e = _shifted(s0, c0, ph_e, ph_e - ph0)
            value, rate = _event(
                mode, t0 + sl, ph_e, ww_e, _acc(s_e, c_e, ww_e, torque, pp), fly, charge_rate,
                dzeta, target, k,
            )  # fmt: skip
            s_new = _clip_step(sl - value / rate, h)
            converged = abs(s_new - sl) <= 1e-16
            sl = s_new
            if converged:
                break
        phi_e, w_e = _rk4(ph0, ww0, s0, c0, torque, sl, pp, acc_start)
        s_e, c_e = math.sin(phi_e), math.cos(phi_e)
        normal, ratio = _force(s_e, c_e, w_e, _acc(s_e, c_e, w_e, torque, pp), pp)
        min_normal = min(min_normal, normal)
        max_ratio = max(max_ratio, ratio)
        tau_end = t0 + sl
    if mode != MODE_HOLD:
        if (flags & FATAL) == 0 and not reached:
            flags |= NO_BRAKE
        if (flags & FATAL) == 0:
            if min_normal <= 0.0:
                flags |= STANCE_PULLS
            if max_ratio > pp[P_MU]:
                flags |= STANCE_SLIPS
    nan = 1.0 if (flags & FATAL) == 0 else math.nan
    t_f, phi_td = out[O_FLIGHT, j], out[O_TD_PHI, j]
    stance_time = out[O_HOLD_LEFT, j] + tau_end
    if pp[P_ELLIPSE] != 0.0:
        stance_dx = _ellipse_roll(phi_td, phi_e, pp)
    else:
        stance_dx = a * (math.sin(phi_e) - math.sin(phi_td)) - r * (phi_e - phi_td)
    out[O_PHI, j] = phi_e * nan
    out[O_PHI_DOT, j] = w_e * nan
    out[O_FLAGS, j] = flags
    out[O_STANCE, j] = stance_time * nan
    out[O_PERIOD, j] = (t_f + stance_time) * nan
    out[O_DISTANCE, j] = (out[O_VX0, j] * t_f + stance_dx) * nan
    out[O_MIN_NORMAL, j] = min_normal
    out[O_MAX_RATIO, j] = max_ratio
    impulse = k * (fly + torque / pp[P_IR] * tau_end - w_e)
    out[O_IMPULSE, j] = impulse if (flags & FATAL) == 0 else math.nan
    return flags


@numba.njit(**_JIT)
def _cycle(phi0, w0, torque, dzeta, pp, mode, out, j):
    """One cycle of cell j into out[:, j] (return_map, angle_section_map or up to the hold-off),
    the torque-on stance stepped on its own. Returns the flags."""
    if not _prestance(phi0, w0, torque, dzeta, pp, mode, out, j):
        return _end(out, j, pp, mode, False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                    out[O_MIN_NORMAL, j], out[O_MAX_RATIO, j])  # fmt: skip
    k, h = pp[P_K], pp[P_STEP]
    torque, fly, dzeta, target = out[O_TORQUE, j], out[O_FLY, j], out[O_DZETA, j], out[O_TARGET, j]
    charge_rate = torque / pp[P_IR]
    min_normal, max_ratio = out[O_MIN_NORMAL, j], out[O_MAX_RATIO, j]
    ph, ww, s, c, tau = (
        out[O_PHI_HOLD, j],
        out[O_W_HOLD, j],
        out[O_S_HOLD, j],
        out[O_C_HOLD, j],
        0.0,
    )
    acc = _acc(s, c, ww, torque, pp)
    if _event(mode, tau, ph, ww, acc, fly, charge_rate, dzeta, target, k)[0] >= 0:
        return _end(out, j, pp, mode, True, ph, ww, 0.0, s, c, acc, min_normal, max_ratio)
    forward = False
    for _ in range(int(pp[P_MAX_STEPS])):
        ph_new, ww_new = _rk4(ph, ww, s, c, torque, h, pp, acc)
        s_new, c_new = math.sin(ph_new), math.cos(ph_new)
        acc_new = _acc(s_new, c_new, ww_new, torque, pp)
        value = _event(mode, tau + h, ph_new, ww_new, acc_new, fly, charge_rate, dzeta, target, k)
        if value[0] >= 0.0:
            return _end(out, j, pp, mode, True, ph, ww, tau, s, c, acc, min_normal, max_ratio)
        if mode == MODE_ANGLE:
            forward = forward or ww_new < 0.0
            if forward and ww_new > 0.0:
                break
        normal, ratio = _force(s_new, c_new, ww_new, acc_new, pp)
        min_normal = min(min_normal, normal)
        max_ratio = max(max_ratio, ratio)
        ph, ww, acc, tau, s, c = ph_new, ww_new, acc_new, tau + h, s_new, c_new
    return _end(out, j, pp, mode, False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, min_normal, max_ratio)


LANES = 8  # cells stepped together in map_cells


@numba.njit(**_JIT)
def _next_cell(nxt, phi0, w0, torque, dzeta, pp, mode, out):
    """Prepare cells from nxt on until one needs a torque-on stance (cells without one are
    finished here). Returns (that cell or -1, the next index)."""
    n = phi0.size
    while nxt < n:
        j = nxt
        nxt += 1
        if _prestance(phi0[j], w0[j], torque[j], dzeta[j], pp, mode, out, j):
            return j, nxt
        _end(out, j, pp, mode, False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
             out[O_MIN_NORMAL, j], out[O_MAX_RATIO, j])  # fmt: skip
    return -1, nxt


@numba.njit(**_JIT)
def map_cells(phi0, w0, torque, dzeta, pp, mode, out):
    """One cycle for every cell (1-D arrays of one length); results in out (N_OUT, n).

    Same arithmetic as `_cycle`, but the torque-on stances of LANES cells are stepped
    together, stage by stage: one cell's RK4 step is a chain of dependent operations, so
    independent cells side by side let the processor overlap them. A lane whose cell ends
    takes the next cell.
    """
    L = LANES
    k, h = pp[P_K], pp[P_STEP]
    max_steps = int(pp[P_MAX_STEPS])
    cell = np.full(L, -1, dtype=np.int64)
    ph = np.zeros(L)
    ww = np.zeros(L)
    sn = np.zeros(L)
    cs = np.zeros(L)
    acc = np.zeros(L)
    tau = np.zeros(L)
    tq = np.zeros(L)
    fly = np.zeros(L)
    rate = np.zeros(L)
    dz = np.zeros(L)
    target = np.zeros(L)
    mn = np.zeros(L)
    mr = np.zeros(L)
    k2p = np.zeros(L)
    k2w = np.zeros(L)
    k3p = np.zeros(L)
    k3w = np.zeros(L)
    k4p = np.zeros(L)
    k4w = np.zeros(L)
    forward = np.zeros(L, dtype=np.bool_)
    steps = np.zeros(L, dtype=np.int64)
    nxt = 0
    active = 0
    for lane in range(L):
        # fill the lanes; a lane is (re)loaded in the loop below by the same code
        cell[lane] = -2
    while True:
        for lane in range(L):
            while cell[lane] == -2:
                j, nxt = _next_cell(nxt, phi0, w0, torque, dzeta, pp, mode, out)
                cell[lane] = j
                if j < 0:
                    break
                ph[lane], ww[lane] = out[O_PHI_HOLD, j], out[O_W_HOLD, j]
                sn[lane], cs[lane] = out[O_S_HOLD, j], out[O_C_HOLD, j]
                tq[lane], fly[lane], dz[lane] = out[O_TORQUE, j], out[O_FLY, j], out[O_DZETA, j]
                target[lane] = out[O_TARGET, j]
                rate[lane] = tq[lane] / pp[P_IR]
                mn[lane], mr[lane] = out[O_MIN_NORMAL, j], out[O_MAX_RATIO, j]
                tau[lane] = 0.0
                forward[lane] = False
                steps[lane] = 0
                acc[lane] = _acc(sn[lane], cs[lane], ww[lane], tq[lane], pp)
                v = _event(mode, 0.0, ph[lane], ww[lane], acc[lane], fly[lane], rate[lane],
                           dz[lane], target[lane], k)  # fmt: skip
                if v[0] >= 0:
                    _end(out, j, pp, mode, True, ph[lane], ww[lane], 0.0, sn[lane], cs[lane],
                         acc[lane], mn[lane], mr[lane])  # fmt: skip
                    cell[lane] = -2
        active = 0
        for lane in range(L):
            if cell[lane] >= 0:
                active += 1
        if active == 0:
            break
        # RK4 stages of all lanes (as _rk4; idle lanes compute on stale values)
        for lane in range(L):
            k2p[lane] = ww[lane] + 0.5 * h * acc[lane]
            p2 = ph[lane] + 0.5 * h * ww[lane]
            s2, c2 = _shifted(sn[lane], cs[lane], p2, p2 - ph[lane])
            k2w[lane] = _acc(s2, c2, k2p[lane], tq[lane], pp)
        for lane in range(L):
            k3p[lane] = ww[lane] + 0.5 * h * k2w[lane]
            p3 = ph[lane] + 0.5 * h * k2p[lane]
            s3, c3 = _shifted(sn[lane], cs[lane], p3, p3 - ph[lane])
            k3w[lane] = _acc(s3, c3, k3p[lane], tq[lane], pp)
        for lane in range(L):
            k4p[lane] = ww[lane] + h * k3w[lane]
            p4 = ph[lane] + h * k3p[lane]
            s4, c4 = _shifted(sn[lane], cs[lane], p4, p4 - ph[lane])
            k4w[lane] = _acc(s4, c4, k4p[lane], tq[lane], pp)
        for lane in range(L):
            j = cell[lane]
            if j < 0:
                continue
            ph_new = ph[lane] + h / 6.0 * (
                ww[lane] + 2.0 * k2p[lane] + 2.0 * k3p[lane] + k4p[lane]
            )
            ww_new = ww[lane] + h / 6.0 * (
                acc[lane] + 2.0 * k2w[lane] + 2.0 * k3w[lane] + k4w[lane]
            )
            s_new, c_new = math.sin(ph_new), math.cos(ph_new)
            acc_new = _acc(s_new, c_new, ww_new, tq[lane], pp)
            v = _event(mode, tau[lane] + h, ph_new, ww_new, acc_new, fly[lane], rate[lane],
                       dz[lane], target[lane], k)  # fmt: skip
            if v[0] >= 0.0:
                _end(out, j, pp, mode, True, ph[lane], ww[lane], tau[lane], sn[lane], cs[lane],
                     acc[lane], mn[lane], mr[lane])  # fmt: skip
                cell[lane] = -2
                continue
            if mode == MODE_ANGLE:
                forward[lane] = forward[lane] or ww_new < 0.0
                if forward[lane] and ww_new > 0.0:
                    _end(out, j, pp, mode, False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, mn[lane],
                         mr[lane])  # fmt: skip
                    cell[lane] = -2
                    continue
            normal, ratio = _force(s_new, c_new, ww_new, acc_new, pp)
            mn[lane] = min(mn[lane], normal)
            mr[lane] = max(mr[lane], ratio)
            ph[lane], ww[lane], acc[lane] = ph_new, ww_new, acc_new
            tau[lane] = tau[lane] + h
            sn[lane], cs[lane] = s_new, c_new
            steps[lane] += 1
            if steps[lane] == max_steps:
                _end(out, j, pp, mode, False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, mn[lane], mr[lane])
                cell[lane] = -2


@numba.njit(**_JIT)
def map_cells_scalar(phi0, w0, torque, dzeta, pp, mode, out):
    """map_cells one cell after the other with `_cycle` (the path of the fixed-point search);
    the tests check that both give the same bits."""
    for j in range(phi0.size):
        _cycle(phi0[j], w0[j], torque[j], dzeta[j], pp, mode, out, j)


# -- fixed points -------------------------------------------------------------------------------


@numba.njit(inline='always', **_JIT)
def _energy(phi, w, pp):
    """takeoff_energy: 1/2 J_C phi_dot^2 + m g a (1 - cos phi) [J]."""
    if pp[P_ELLIPSE] != 0.0:
        _sx, sy, _rho, j = _ellipse_sigma(math.sin(phi), math.cos(phi), pp)
        return 0.5 * j * (w * w) + pp[P_M] * pp[P_G] * (-sy - pp[P_REST])
    c = math.cos(phi)
    return 0.5 * (pp[P_JA] - pp[P_JB] * c) * (w * w) + pp[P_MGA] * (1.0 - c)


@numba.njit(**_JIT)
def _energy_torque(phi0, w0, dz, pp, scratch):
    """fixed_points.energy_torque for one cell (4 iterations at most)."""
    e0 = _energy(phi0, w0, pp)
    scale = pp[P_TSCALE]
    torque = 0.2 / scale
    result = math.nan
    for _ in range(4):
        _cycle(phi0, w0, torque, dz, pp, MODE_HOLD, scratch, 0)
        ph, wh = scratch[O_PHI_HOLD, 0], scratch[O_W_HOLD, 0]
        new = (e0 - _energy(ph, wh, pp)) / (ph - phi0)
        new = new / scale if math.isfinite(new) and new > 0.0 else math.nan
        result = new
        if pp[P_GATING_HOLD] == 0.0:
            break
        again = (
            scratch[O_FLIGHT, 0] > pp[P_HOLD]
            and math.isfinite(new)
            and abs(new - torque) > 1e-13 * abs(new)
        )
        torque = new if math.isfinite(new) else 0.2 / scale
        if not again:
            break
    return result


@numba.njit(**_JIT)
def _section_residual(phi0, w0, dz, pp, torque_max, scratch):
    """fixed_points.section_residual for one cell -> (residual [N*m*s], torque [N*m])."""
    torque = _energy_torque(phi0, w0, dz, pp, scratch)
    ok = math.isfinite(torque) and torque <= torque_max
    _cycle(phi0, w0, torque if ok else 0.1, dz, pp, MODE_ANGLE, scratch, 0)
    residual = scratch[O_IMPULSE, 0] - dz if ok else math.nan
    return residual, torque


@numba.njit(inline='always', **_JIT)
def _map_residual(phi0, w0, torque, dz, pp, scratch):
    """Gamma(z0; beta) - z0 -> (d phi, d phi_dot, fatal, flags)."""
    flags = _cycle(phi0, w0, torque, dz, pp, MODE_IMPULSE, scratch, 0)
    return (
        scratch[O_PHI, 0] - phi0,
        scratch[O_PHI_DOT, 0] - w0,
        (flags & FATAL) != 0,
        flags,
    )


@numba.njit(**_JIT)
def _evaluate(phi0, w0, t, d, pp, scratch):
    """Residual and forward-difference Jacobian at beta = (t, d) (polish_fixed_points)."""
    dxt = max(abs(t) * 1e-7, 1e-10)
    dxd = max(abs(d) * 1e-7, 1e-10)
    r0p, r0w, f0, flags = _map_residual(phi0, w0, t, d, pp, scratch)
    r1p, r1w, f1, _ = _map_residual(phi0, w0, t + dxt, d, pp, scratch)
    r2p, r2w, f2, _ = _map_residual(phi0, w0, t, d + dxd, pp, scratch)
    j00 = (r1p - r0p) / dxt
    j10 = (r1w - r0w) / dxt
    j01 = (r2p - r0p) / dxd
    j11 = (r2w - r0w) / dxd
    return r0p, r0w, j00, j01, j10, j11, f0 or f1 or f2, flags


@numba.njit(**_JIT)
def _polish(phi0, w0, t, d, pp, bounds, tol, max_iter, scratch):
    """polish_fixed_points for one cell -> (torque, impulse, residual, flags, iterations)."""
    t_lo, d_lo, t_hi, d_hi = bounds[0], bounds[1], bounds[2], bounds[3]
    valid = math.isfinite(phi0) and math.isfinite(w0) and math.isfinite(t) and math.isfinite(d)
    if not valid:
        return math.nan, math.nan, math.inf, 0, 0
    t = min(max(t, t_lo), t_hi)
    d = min(max(d, d_lo), d_hi)
    rp, rw, j00, j01, j10, j11, fatal, flags = _evaluate(phi0, w0, t, d, pp, scratch)
    if fatal:
        rp, rw = math.inf, math.inf
    norm = max(abs(rp), abs(rw))
    damping = 1.0
    iterations = 0
    active = math.isfinite(norm) and norm > tol
    for _ in range(max_iter):
        if not active:
            break
        iterations += 1
        det = j00 * j11 - j01 * j10
        st = -(j11 * rp - j01 * rw) / det
        sd = -(j00 * rw - j10 * rp) / det
        if not math.isfinite(st):
            st = 0.0
        if not math.isfinite(sd):
            sd = 0.0
        tt = min(max(t + damping * st, t_lo), t_hi)
        td = min(max(d + damping * sd, d_lo), d_hi)
        q = _evaluate(phi0, w0, tt, td, pp, scratch)
        norm_t = math.inf if q[6] else max(abs(q[0]), abs(q[1]))
        if norm_t < norm:
            t, d = tt, td
            rp, rw, j00, j01, j10, j11 = q[0], q[1], q[2], q[3], q[4], q[5]
            norm = norm_t
            flags = q[7]
            damping = min(1.0, damping * 2.0)
        else:
            damping *= 0.25
        active = norm > tol and damping > 1e-4
    return t, d, norm, flags, iterations


@numba.njit(**_JIT)
def solve_cells(phi0, w0, pp, scan, bounds, tol, out):
    """solve_fixed_points for every cell: out (7, n) = torque, impulse_limit, residual,
    converged, flags, iterations, bracketed. scan: the dzeta grid of the impulse scan;
    bounds: (T_lo, dzeta_lo, T_hi, dzeta_hi)."""
    scratch = np.empty((N_OUT, 1))
    torque_max = bounds[2]
    for j in range(phi0.size):
        p0, q0 = phi0[j], w0[j]
        t = math.nan
        dz = math.nan
        bracketed = False
        if math.isfinite(p0) and math.isfinite(q0):
            # impulse scan: the first sign change + -> (-, 0)
            prev = _section_residual(p0, q0, scan[0], pp, torque_max, scratch)[0]
            lo = hi = math.nan
            for i in range(1, scan.size):
                cur = _section_residual(p0, q0, scan[i], pp, torque_max, scratch)[0]
                if prev > 0.0 and cur <= 0.0:
                    lo, hi = scan[i - 1], scan[i]
                    bracketed = True
                    break
                prev = cur
            if bracketed:
                dz = _refine(p0, q0, lo, hi, pp, torque_max, scratch)
                t = _energy_torque(p0, q0, dz, pp, scratch)
        tq, d, norm, flags, iterations = _polish(p0, q0, t, dz, pp, bounds, tol, 12, scratch)
        out[0, j] = tq
        out[1, j] = d
        out[2, j] = norm
        out[3, j] = 1.0 if norm <= tol else 0.0
        out[4, j] = flags
        out[5, j] = iterations
        out[6, j] = 1.0 if bracketed else 0.0


@numba.njit(**_JIT)
def _refine(phi0, w0, lo, hi, pp, torque_max, scratch):
    """refine_impulse for one cell: Illinois regula falsi inside [lo, hi]."""
    f_lo = _section_residual(phi0, w0, lo, pp, torque_max, scratch)[0]
    f_hi = _section_residual(phi0, w0, hi, pp, torque_max, scratch)[0]
    side = 0
    tol = 1e-14
    for _ in range(60):
        x = (lo * f_hi - hi * f_lo) / (f_hi - f_lo)
        if not (math.isfinite(x) and x > lo and x < hi):
            x = 0.5 * (lo + hi)
        f = _section_residual(phi0, w0, x, pp, torque_max, scratch)[0]
        if not math.isfinite(f):
            f = -1.0
        pos = f > 0.0
        if pos:
            lo, f_lo = x, f
            if side == 1:
                f_hi = 0.5 * f_hi
            side = 1
        else:
            hi, f_hi = x, f
            if side == -1:
                f_lo = 0.5 * f_lo
            side = -1
        if hi - lo <= tol * hi:
            break
    x = (lo * f_hi - hi * f_lo) / (f_hi - f_lo)
    if math.isfinite(x) and x >= lo and x <= hi:
        return x
    return 0.5 * (lo + hi)


@numba.njit(**_JIT)
def energy_torque_cells(phi0, w0, dz, pp, out):
    """energy_torque for every cell into out (n,)."""
    scratch = np.empty((N_OUT, 1))
    for j in range(phi0.size):
        out[j] = _energy_torque(phi0[j], w0[j], dz[j], pp, scratch)
