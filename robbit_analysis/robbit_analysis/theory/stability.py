"""Stability of fixed points: the linearised return map (eq 18) and what unstable points do.

The Jacobian A = dGamma/dz at (phi*, phi_dot*) with the control beta* held fixed is taken by
central finite differences, at two step sizes: the eigenvalues at both are reported with
their difference, so a step that is too coarse (truncation) or too fine (round-off, the
map's event and integrator noise) shows. Unstable points are classified by iterating the
map from a slightly perturbed fixed point: the paper finds they settle on a period-2 cycle.

Vectorised over arrays of fixed points. Units: rad, rad/s, N*m, N*m*s.
"""

from dataclasses import dataclass

import numpy as np

from robbit_analysis.theory.return_map import FATAL, MapParams, flag_reason, return_map

DEFAULT_STEPS = (1e-5, 1e-6)


def map_jacobian(phi0, phi_dot0, torque, impulse_limit, params, step=1e-5, backend='numba'):
    """A (n, 2, 2) of eq 18 by central differences; NaN where the map is not computable.

    step: absolute in phi [rad]; in phi_dot it is step * max(1, |phi_dot|) [rad/s].
    """
    phi0, w0, torque, dz = (
        np.asarray(v, dtype=float).ravel()
        for v in np.broadcast_arrays(phi0, phi_dot0, torque, impulse_limit)
    )
    n = phi0.size
    hp = np.full(n, step)
    hw = step * np.maximum(1.0, np.abs(w0))
    phis = np.concatenate([phi0 + hp, phi0 - hp, phi0, phi0])
    ws = np.concatenate([w0, w0, w0 + hw, w0 - hw])
    res = return_map(phis, ws, np.tile(torque, 4), np.tile(dz, 4), params, backend=backend)
    bad = ((res.flags & FATAL) != 0).reshape(4, n).any(axis=0)
    out_phi = res.phi.reshape(4, n)
    out_w = res.phi_dot.reshape(4, n)
    jac = np.empty((n, 2, 2))
    jac[:, 0, 0] = (out_phi[0] - out_phi[1]) / (2 * hp)
    jac[:, 1, 0] = (out_w[0] - out_w[1]) / (2 * hp)
    jac[:, 0, 1] = (out_phi[2] - out_phi[3]) / (2 * hw)
    jac[:, 1, 1] = (out_w[2] - out_w[3]) / (2 * hw)
    jac[bad] = np.nan
    return jac


def eigenvalues_2x2(jac):
    """Eigenvalues (n, 2) complex of 2x2 matrices, largest modulus first."""
    tr = jac[:, 0, 0] + jac[:, 1, 1]
    det = jac[:, 0, 0] * jac[:, 1, 1] - jac[:, 0, 1] * jac[:, 1, 0]
    root = np.sqrt((0.25 * tr**2 - det).astype(complex))
    lam = np.stack([0.5 * tr + root, 0.5 * tr - root], axis=1)
    order = np.argsort(-np.abs(lam), axis=1)
    return np.take_along_axis(lam, order, axis=1)


@dataclass
class Stability:
    """eigenvalues (n, 2) at the finer step; eig_max_abs; step_change: largest change of an
    eigenvalue between the two steps (the convergence check); jacobian (n, 2, 2)."""

    eigenvalues: np.ndarray
    eig_max_abs: np.ndarray
    step_change: np.ndarray
    jacobian: np.ndarray


def fixed_point_stability(
    phi0, phi_dot0, torque, impulse_limit, params, steps=DEFAULT_STEPS, backend='numba'
):
    """Eigenvalues of the linearised map at fixed points, with a two-step convergence check."""
    results = []
    for step in steps:
        jac = map_jacobian(phi0, phi_dot0, torque, impulse_limit, params, step, backend)
        results.append((jac, eigenvalues_2x2(jac)))
    (_, lam_a), (jac_b, lam_b) = results[0], results[-1]
    change = np.max(np.abs(lam_a - lam_b), axis=1)
    return Stability(
        eigenvalues=lam_b, eig_max_abs=np.abs(lam_b[:, 0]), step_change=change, jacobian=jac_b
    )


def map_power(phi, phi_dot, torque, impulse_limit, params, k, backend='numba'):
    """Gamma^k: k cycles with a fixed control; returns (phi, phi_dot, flags)."""
    flags = np.zeros(np.size(phi), dtype=np.int64)
    for _ in range(k):
        res = return_map(phi, phi_dot, torque, impulse_limit, params, backend=backend)
        flags |= res.flags
        phi, phi_dot = res.phi, res.phi_dot
    return phi, phi_dot, flags


def periodic_orbit(
    phi, phi_dot, torque, impulse_limit, params, k, iterations=8, step=1e-6, backend='numba'
):
    """Newton on Gamma^k(z) = z from z (vectorised); returns (phi, phi_dot, residual,
    eig_max_abs of the k-cycle, flags)."""
    phi, w, torque, dz = (
        np.array(v, dtype=float).ravel()
        for v in np.broadcast_arrays(phi, phi_dot, torque, impulse_limit)
    )
    n = phi.size
    hw = step * np.maximum(1.0, np.abs(w))
    jac = np.full((n, 2, 2), np.nan)
    residual = np.full(n, np.inf)
    flags = np.zeros(n, dtype=np.int64)
    for it in range(iterations + 1):
        ph = np.concatenate([phi, phi + step, phi, phi - step, phi])
        ww = np.concatenate([w, w, w + hw, w, w - hw])
        out_p, out_w, fl = map_power(
            ph, ww, np.tile(torque, 5), np.tile(dz, 5), params, k, backend
        )
        out_p, out_w, fl = out_p.reshape(5, n), out_w.reshape(5, n), fl.reshape(5, n)
        flags = np.bitwise_or.reduce(fl, axis=0)
        r = np.stack([out_p[0] - phi, out_w[0] - w], axis=1)
        residual = np.max(np.abs(r), axis=1)
        jac[:, 0, 0] = (out_p[1] - out_p[3]) / (2 * step)
        jac[:, 1, 0] = (out_w[1] - out_w[3]) / (2 * step)
        jac[:, 0, 1] = (out_p[2] - out_p[4]) / (2 * hw)
        jac[:, 1, 1] = (out_w[2] - out_w[4]) / (2 * hw)
        if it == iterations or np.all(~np.isfinite(residual) | (residual < 1e-12)):
            break
        with np.errstate(invalid='ignore', divide='ignore'):
            delta = np.linalg.solve(jac - np.eye(2), -r[:, :, None])[:, :, 0]
        good = np.all(np.isfinite(delta), axis=1) & np.isfinite(residual)
        phi = np.where(good, phi + delta[:, 0], phi)
        w = np.where(good, w + delta[:, 1], w)
    eig = np.abs(eigenvalues_2x2(np.where(np.isfinite(jac), jac, np.nan))[:, 0])
    return phi, w, residual, eig, flags


def classify_unstable(
    phi0,
    phi_dot0,
    torque,
    impulse_limit,
    params=None,
    n_iter=100,
    perturbation=1e-3,
    max_period=2,
    backend='numba',
):
    """Where the map goes from an unstable fixed point, by iterating it (paper III-B).

    Iterates n_iter cycles with the fixed control from z* + perturbation along the dominant
    eigenvector, then Newton on Gamma^k(z) = z from the last iterate (k = 2..max_period,
    then 1) confirms the cycle it is heading for (residual < 1e-9, stable, not z* itself).
    Labels: 'period-k' ('period-1': it settled on another fixed point), the failure that
    ended the orbit in the sim's terms ('no_takeoff', 'pulling_ground', 'friction_above_mu',
    ...), or 'unsettled' (no cycle within n_iter, e.g. a slow drift when |lambda| ~ 1).
    """
    p = MapParams.default() if params is None else params
    phi0, w0, torque, dz = (
        np.asarray(v, dtype=float).ravel()
        for v in np.broadcast_arrays(phi0, phi_dot0, torque, impulse_limit)
    )
    n = phi0.size
    labels = np.full(n, 'unsettled', dtype=object)
    if n == 0:
        return []
    jac = map_jacobian(phi0, w0, torque, dz, p, 1e-5, backend)
    ok = np.all(np.isfinite(jac), axis=(1, 2))
    labels[~ok] = 'not_computable'
    jac = np.where(ok[:, None, None], jac, np.eye(2))
    lam, vec = np.linalg.eig(jac)
    lead = np.argmax(np.abs(lam), axis=1)
    v = np.real(vec[np.arange(n), :, lead])
    v /= np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-300)
    cur = np.flatnonzero(ok)
    phi = phi0[cur] + perturbation * v[cur, 0]
    w = w0[cur] + perturbation * v[cur, 1] * np.maximum(1.0, np.abs(w0[cur]))
    width = 3 * max_period
    hist = np.full((cur.size, width, 2), np.nan)
    for _ in range(n_iter):
        if cur.size == 0:
            break
        res = return_map(phi, w, torque[cur], dz[cur], p, backend=backend)
        # Admissibility matters here: a cycle that would lift off or slip in the sim ends
        # the orbit as much as a fatal one.
        failed = res.flags != 0
        if failed.any():
            labels[cur[failed]] = [flag_reason(f) for f in res.flags[failed]]
            keep = ~failed
            cur, hist = cur[keep], hist[keep]
            phi, w = res.phi[keep], res.phi_dot[keep]
        else:
            phi, w = res.phi, res.phi_dot
        hist = np.roll(hist, -1, axis=1)
        hist[:, -1, 0], hist[:, -1, 1] = phi, w
    if cur.size == 0:
        return list(labels)
    # The slow eigenvalue (|lambda| ~ 0.9-1 here) makes plain iteration converge slowly, so
    # Newton on Gamma^k from the last iterate finishes the job: a confirmed, stable k-cycle
    # that is not z* itself is where the orbit goes.
    todo = np.ones(cur.size, dtype=bool)
    for k in range(2, max_period + 1) if max_period >= 2 else ():
        sel = np.flatnonzero(todo)
        if sel.size == 0:
            break
        idx = cur[sel]
        ph, ww, residual, eig, flags = periodic_orbit(
            phi[sel], w[sel], torque[idx], dz[idx], p, k, backend=backend
        )
        # A k-cycle must not be the fixed point itself (or a shorter cycle).
        ph1, ww1, _ = map_power(ph, ww, torque[idx], dz[idx], p, 1, backend)
        distinct = np.abs(ph1 - ph) + np.abs(ww1 - ww) > 1e-6
        confirmed = (residual < 1e-9) & (eig < 1.0) & (flags == 0) & distinct
        labels[idx[confirmed]] = f'period-{k}'
        todo[sel[confirmed]] = False
    sel = np.flatnonzero(todo)
    if sel.size:
        idx = cur[sel]
        ph, ww, residual, eig, flags = periodic_orbit(
            phi[sel], w[sel], torque[idx], dz[idx], p, 1, backend=backend
        )
        away = (np.abs(ph - phi0[idx]) > 1e-6) | (np.abs(ww - w0[idx]) > 1e-6)
        confirmed = (residual < 1e-9) & (eig < 1.0) & (flags == 0) & away
        labels[idx[confirmed]] = 'period-1'
    return list(labels)
