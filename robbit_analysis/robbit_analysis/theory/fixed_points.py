"""Fixed-point controls beta* = (T*, dzeta_lim*) of the return map (paper Section III-A).

For a take-off state z0 = (phi0, phi_dot0), given as take-off angle and take-off energy
(docs/design.md §2), find the control that maps z0 onto itself: Gamma(z0; beta*) = z0.
Eq 16's cost compares phi_dot and the transferred impulse after a stance stopped at phi0; the
map here stops the stance at the impulse limit (as the controller does), so the two
recurring quantities are phi and phi_dot and the residual is Gamma(z0) - z0 - the same
fixed points. All cells of a grid are solved together on the vectorised map;
`solve_fixed_point_scipy` is the same problem for one point with scipy.optimize.root, used
to cross-check the vectorised solver.

Search: eq 15 conserves H = E + T phi while the torque is on, so for a trial impulse limit
the torque that brings the body back to phi0 with exactly phi_dot0 follows from the energy
balance; eq 16 then reduces to one scalar residual in dzeta_lim (the impulse the flywheel
would transfer on the return to phi0, minus dzeta_lim). A geometric scan brackets its
smallest root, regula falsi refines it, and Newton on the full map polishes beta* to
round-off. No initial guess or neighbour continuation is needed, so cells are independent.

Backends (`backend=`): 'numba' (default) runs the whole search of a cell (scan, regula falsi,
Newton, each on the compiled cycle) in one compiled loop over the cells
(theory/compiled.py `solve_cells`) and the stability on the compiled map, and a grid splits
over threads (the kernels release the GIL); 'numpy' is the vectorised reference below, over
processes. Both give the same fixed points to round-off (tested).

Why a cell has no admissible fixed point: 'energy_below_posture' (the energy does not even
pay the posture's potential m g a (1 - cos phi0)), 'no_takeoff' (eq 6), 'pulling_ground' (the
bilateral no-slip stance needs a negative normal force: the sim would fly), 'friction_above_mu'
(touchdown or stance need more than mu), 'no_fixed_point' (no root on the scan), 'not_converged'.
"""

from dataclasses import dataclass

import numpy as np
import scipy.optimize

from robbit_analysis.theory.return_map import (
    FATAL,
    MapParams,
    _kernels,
    _takeoff_flight_impact,
    angle_section_map,
    check_backend,
    contact_inertia,
    flag_reason,
    kernel_params,
    posture_energy,
    return_map,
    takeoff_energy,
)
from robbit_analysis.theory.stability import classify_unstable, fixed_point_stability

RESIDUAL_TOL = 1e-11
TORQUE_BOUNDS = (1e-4, 5.0)
IMPULSE_BOUNDS = (1e-5, 1.0)
IMPULSE_SCAN = (0.005, 0.4)


def takeoff_state(angle, energy, params):
    """phi_dot0 [rad/s] (< 0, forward) of the rolling state with take-off energy [J] at
    angle [rad]; NaN where the energy is below the posture's potential energy."""
    angle = np.asarray(angle, dtype=float)
    kinetic = np.asarray(energy, dtype=float) - posture_energy(angle, params)
    with np.errstate(invalid='ignore'):
        return np.where(
            kinetic >= 0.0,
            -np.sqrt(2.0 * np.maximum(kinetic, 0.0) / contact_inertia(angle, params)),
            np.nan,
        )


def energy_torque(phi0, phi_dot0, impulse_limit, params, iterations=4, backend='numba'):
    """Torque [N*m] that closes the stance energy balance for a given impulse limit.

    Eq 15 conserves H = 1/2 J_C phi_dot^2 + m g a (1 - cos phi) + T phi while the torque is
    on, so from the state at the end of the torque hold-off (phi_h, phi_dot_h) the body comes
    back to phi0 with phi_dot0 exactly when T = (E0 - E_h) / (phi_h - phi0) at the flywheel
    (returned on params.torque_reference's side). The hold-off
    state depends on T only if the flight outlasts the hold-off; a short fixed-point iteration
    covers that. Returns the torque (NaN where no positive torque closes the balance).
    """
    p = params
    phi0, phi_dot0, impulse_limit = (
        np.asarray(v, dtype=float).ravel() for v in (phi0, phi_dot0, impulse_limit)
    )
    if check_backend(backend) == 'numba':
        if iterations != 4:
            raise ValueError('the compiled energy_torque runs 4 iterations')
        out = np.empty(phi0.size)
        _kernels().energy_torque_cells(phi0, phi_dot0, impulse_limit, kernel_params(p), out)
        return out
    e0 = takeoff_energy(phi0, phi_dot0, p)
    # the balance gives the flywheel torque; the map takes (and this returns) the torque on
    # torque_reference's side. The first trial is 0.2 N*m at the flywheel in either reading.
    scale = p.torque_scale
    torque = np.full(phi0.shape, 0.2 / scale)
    result = np.full(phi0.shape, np.nan)
    todo = np.arange(phi0.size)
    for _ in range(iterations):
        c = _takeoff_flight_impact(
            phi0[todo], phi_dot0[todo], torque[todo], impulse_limit[todo], p
        )
        e_h = takeoff_energy(c.phi_hold, c.w_hold, p)
        with np.errstate(divide='ignore', invalid='ignore'):
            new = (e0[todo] - e_h) / (c.phi_hold - phi0[todo])
        new = np.where(np.isfinite(new) & (new > 0.0), new / scale, np.nan)
        result[todo] = new
        if p.torque_gating != 'hold':
            break
        # Only cycles whose flight outlasts the hold-off depend on T before the stance.
        again = (
            (c.t_f > p.hold_time)
            & np.isfinite(new)
            & (np.abs(new - torque[todo]) > 1e-13 * np.abs(new))
        )
        torque[todo] = np.where(np.isfinite(new), new, 0.2 / scale)
        todo = todo[again]
        if todo.size == 0:
            break
    return result


def section_residual(phi0, phi_dot0, impulse_limit, params, backend='numba'):
    """Eq 16's impulse term for a given dzeta_lim with the energy-balance torque.

    Returns (impulse at the return to phi0 minus dzeta_lim [N*m*s], torque [N*m], flags).
    The phi_dot term of eq 16 vanishes by construction of the torque, so fixed points are
    the roots of this scalar function of dzeta_lim.
    """
    phi0, w0, dz = (np.asarray(v, dtype=float) for v in (phi0, phi_dot0, impulse_limit))
    torque = energy_torque(phi0, w0, dz, params, backend=backend)
    ok = np.isfinite(torque) & (torque <= TORQUE_BOUNDS[1])
    res, impulse = angle_section_map(
        phi0, w0, np.where(ok, torque, 0.1), dz, params, backend=backend
    )
    residual = np.where(ok, impulse - dz, np.nan)
    return residual, torque, res.flags


def impulse_scan(phi0, phi_dot0, params, n_scan=24, bounds=IMPULSE_SCAN, backend='numba'):
    """Bracket the smallest dzeta_lim root of `section_residual` on a geometric scan.

    Returns (lo, hi, found): residual(lo) > 0 > residual(hi) where found.
    """
    phi0 = np.asarray(phi0, dtype=float).ravel()
    w0 = np.asarray(phi_dot0, dtype=float).ravel()
    n = phi0.size
    grid = np.geomspace(bounds[0], bounds[1], n_scan)
    res, _, _ = section_residual(
        np.repeat(phi0, n_scan), np.repeat(w0, n_scan), np.tile(grid, n), params, backend
    )
    res = res.reshape(n, n_scan)
    change = (res[:, :-1] > 0.0) & (res[:, 1:] <= 0.0)
    found = change.any(axis=1)
    first = np.argmax(change, axis=1)
    return grid[first], grid[first + 1], found


def refine_impulse(phi0, phi_dot0, lo, hi, params, iterations=60, tol=1e-14, backend='numba'):
    """Illinois regula falsi on section_residual inside [lo, hi] (vectorised)."""
    f_lo, _, _ = section_residual(phi0, phi_dot0, lo, params, backend)
    f_hi, _, _ = section_residual(phi0, phi_dot0, hi, params, backend)
    side = np.zeros(lo.shape, dtype=int)
    todo = np.arange(lo.size)
    out_lo, out_hi, out_flo, out_fhi = lo.copy(), hi.copy(), f_lo.copy(), f_hi.copy()
    for _ in range(iterations):
        with np.errstate(divide='ignore', invalid='ignore'):
            x = (lo * f_hi - hi * f_lo) / (f_hi - f_lo)
        x = np.where(np.isfinite(x) & (x > lo) & (x < hi), x, 0.5 * (lo + hi))
        f, _, _ = section_residual(phi0, phi_dot0, x, params, backend)
        f = np.where(np.isfinite(f), f, -1.0)  # treat a failed cycle as past the root
        pos = f > 0.0
        lo, f_lo = np.where(pos, x, lo), np.where(pos, f, f_lo)
        hi, f_hi = np.where(pos, hi, x), np.where(pos, f_hi, f)
        # Illinois: halve the stale end's value when the same side moves twice.
        f_hi = np.where(pos & (side == 1), 0.5 * f_hi, f_hi)
        f_lo = np.where(~pos & (side == -1), 0.5 * f_lo, f_lo)
        side = np.where(pos, 1, -1)
        if np.all(hi - lo <= tol * hi):
            break
        # An element whose bracket has closed stops (its result does not depend on the batch).
        live = hi - lo > tol * hi
        if not live.all():
            done = ~live
            out_lo[todo[done]], out_hi[todo[done]] = lo[done], hi[done]
            out_flo[todo[done]], out_fhi[todo[done]] = f_lo[done], f_hi[done]
            todo, phi0, phi_dot0 = todo[live], phi0[live], phi_dot0[live]
            lo, hi, f_lo, f_hi, side = lo[live], hi[live], f_lo[live], f_hi[live], side[live]
    out_lo[todo], out_hi[todo], out_flo[todo], out_fhi[todo] = lo, hi, f_lo, f_hi
    lo, hi, f_lo, f_hi = out_lo, out_hi, out_flo, out_fhi
    with np.errstate(divide='ignore', invalid='ignore'):
        x = (lo * f_hi - hi * f_lo) / (f_hi - f_lo)
    return np.where(np.isfinite(x) & (x >= lo) & (x <= hi), x, 0.5 * (lo + hi))


def _residual(res, phi0, w0):
    return res.phi - phi0, res.phi_dot - w0


@dataclass
class FixedPointSolution:
    """torque, impulse_limit: beta* [N*m, N*m*s]; residual: max(|d phi|, |d phi_dot|) of
    Gamma(z0) - z0; converged; flags: the map's flags at beta* (admissibility);
    bracketed: the impulse scan found a sign change (False: no fixed point on the scan)."""

    torque: np.ndarray
    impulse_limit: np.ndarray
    residual: np.ndarray
    converged: np.ndarray
    flags: np.ndarray
    iterations: np.ndarray
    bracketed: np.ndarray


def solve_fixed_points(phi0, phi_dot0, params, tol=RESIDUAL_TOL, backend='numba'):
    """beta* for many take-off states at once (1-D arrays): impulse scan, regula falsi on
    eq 16's reduced residual, then Newton on the full map Gamma(z0; beta) - z0.

    backend 'numba': the whole search of every cell in one compiled call; 'numpy': the
    vectorised reference."""
    p = params
    phi0 = np.asarray(phi0, dtype=float).ravel()
    w0 = np.asarray(phi_dot0, dtype=float).ravel()
    n = phi0.size
    if check_backend(backend) == 'numba':
        k = _kernels()
        out = np.empty((7, n))
        bounds = np.array(
            [TORQUE_BOUNDS[0], IMPULSE_BOUNDS[0], TORQUE_BOUNDS[1], IMPULSE_BOUNDS[1]]
        )
        k.solve_cells(
            phi0, w0, kernel_params(p), np.geomspace(*IMPULSE_SCAN, 24), bounds, tol, out
        )
        return FixedPointSolution(
            torque=out[0],
            impulse_limit=out[1],
            residual=out[2],
            converged=out[3] != 0.0,
            flags=out[4].astype(np.int64),
            iterations=out[5].astype(np.int64),
            bracketed=out[6] != 0.0,
        )
    valid = np.isfinite(phi0) & np.isfinite(w0)
    torque = np.full(n, np.nan)
    impulse = np.full(n, np.nan)
    bracketed = np.zeros(n, dtype=bool)
    idx = np.flatnonzero(valid)
    if idx.size:
        lo, hi, found = impulse_scan(phi0[idx], w0[idx], p, backend=backend)
        bracketed[idx] = found
        idx = idx[found]
    if idx.size:
        dz = refine_impulse(phi0[idx], w0[idx], lo[found], hi[found], p, backend=backend)
        t = energy_torque(phi0[idx], w0[idx], dz, p, backend=backend)
        torque[idx], impulse[idx] = t, dz
    sol = polish_fixed_points(phi0, w0, torque, impulse, p, tol=tol, backend=backend)
    sol.bracketed = bracketed
    return sol


def polish_fixed_points(
    phi0, phi_dot0, torque, impulse_limit, params, tol=RESIDUAL_TOL, max_iter=12, backend='numba'
):
    """Damped Newton on Gamma(z0; beta) - z0 for beta = (T, dzeta), finite-difference Jacobian.

    Cells with a NaN guess are left unconverged.
    """
    p = params
    phi0 = np.asarray(phi0, dtype=float).ravel()
    w0 = np.asarray(phi_dot0, dtype=float).ravel()
    n = phi0.size
    x = np.stack(
        [
            np.asarray(torque, dtype=float).ravel() * np.ones(n),
            np.asarray(impulse_limit, dtype=float).ravel() * np.ones(n),
        ],
        axis=1,
    )
    lower = np.array([TORQUE_BOUNDS[0], IMPULSE_BOUNDS[0]])
    upper = np.array([TORQUE_BOUNDS[1], IMPULSE_BOUNDS[1]])
    valid = np.isfinite(phi0) & np.isfinite(w0) & np.all(np.isfinite(x), axis=1)
    x = np.where(valid[:, None], np.clip(x, lower, upper), np.nan)

    def evaluate(xs, idx):
        """Residuals and forward-difference Jacobians at xs (m, 2) for cells idx."""
        m = len(idx)
        dx = np.maximum(np.abs(xs) * 1e-7, 1e-10)
        t = np.concatenate([xs[:, 0], xs[:, 0] + dx[:, 0], xs[:, 0]])
        d = np.concatenate([xs[:, 1], xs[:, 1], xs[:, 1] + dx[:, 1]])
        ph = np.tile(phi0[idx], 3)
        ww = np.tile(w0[idx], 3)
        res = return_map(ph, ww, t, d, p, backend=backend)
        r_phi, r_w = _residual(res, ph, ww)
        r = np.stack([r_phi, r_w], axis=1).reshape(3, m, 2)
        fatal = ((res.flags & FATAL) != 0).reshape(3, m).any(axis=0)
        jac = np.stack([(r[1] - r[0]) / dx[:, :1], (r[2] - r[0]) / dx[:, 1:]], axis=2)
        return r[0], jac, fatal, res.flags[:m]

    r = np.full((n, 2), np.inf)
    jac = np.full((n, 2, 2), np.nan)
    flags = np.zeros(n, dtype=np.int64)
    idx = np.flatnonzero(valid)
    if idx.size:
        r0, j0, fatal0, f0 = evaluate(x[idx], idx)
        r[idx] = np.where(fatal0[:, None], np.inf, r0)
        jac[idx] = j0
        flags[idx] = f0
    norm = np.max(np.abs(r), axis=1)
    damping = np.ones(n)
    iterations = np.zeros(n, dtype=np.int64)
    active = valid & np.isfinite(norm) & (norm > tol)
    for _ in range(max_iter):
        idx = np.flatnonzero(active)
        if idx.size == 0:
            break
        iterations[idx] += 1
        with np.errstate(invalid='ignore', divide='ignore'):
            step = -np.linalg.solve(jac[idx], r[idx][:, :, None])[:, :, 0]
        step = np.where(np.isfinite(step), step, 0.0)
        trial = np.clip(x[idx] + damping[idx, None] * step, lower, upper)
        r_t, j_t, fatal_t, f_t = evaluate(trial, idx)
        norm_t = np.where(fatal_t, np.inf, np.max(np.abs(r_t), axis=1))
        better = norm_t < norm[idx]
        acc = idx[better]
        x[acc] = trial[better]
        r[acc] = r_t[better]
        jac[acc] = j_t[better]
        norm[acc] = norm_t[better]
        flags[acc] = f_t[better]
        damping[acc] = np.minimum(1.0, damping[acc] * 2.0)
        damping[idx[~better]] *= 0.25
        active = valid & (norm > tol) & (damping > 1e-4)
    converged = valid & (norm <= tol)
    return FixedPointSolution(
        torque=x[:, 0],
        impulse_limit=x[:, 1],
        residual=norm,
        converged=converged,
        flags=flags,
        iterations=iterations,
        bracketed=np.isfinite(x[:, 0]),
    )


def solve_fixed_point_scipy(phi0, phi_dot0, params, guess, backend='numba'):
    """One fixed point with scipy.optimize.root (hybr) on the same map; (T, dzeta, ok)."""

    def residual(x):
        res = return_map(phi0, phi_dot0, x[0], x[1], params, backend=backend)
        if res.flags[0] & FATAL:
            return np.array([1e3, 1e3])
        return np.array([res.phi[0] - phi0, res.phi_dot[0] - phi_dot0])

    sol = scipy.optimize.root(
        residual, np.asarray(guess, dtype=float), method='hybr', options={'xtol': 1e-13}
    )
    ok = bool(sol.success) and float(np.max(np.abs(residual(sol.x)))) < 1e-9
    return float(sol.x[0]), float(sol.x[1]), ok


STATUS_STABLE = 'stable'
STATUS_UNSTABLE = 'unstable'


@dataclass
class FixedPointGrid:
    """Fixed points on an angle x energy grid; arrays of shape (n_angle, n_energy).

    status: 'stable' / 'unstable' (admissible fixed points), else why there is none:
    'energy_below_posture', 'pulling_ground', 'friction_above_mu', 'no_takeoff',
    'no_fixed_point' (no root of eq 16 on the impulse scan), 'not_converged'.
    orbit: for unstable points, where the iterated map goes ('period-2', ...).
    speed [m/s], impulse_per_distance [N*m*s/m], period [s], flight_fraction of the
    fixed-point cycle itself.
    """

    angles: np.ndarray
    energies: np.ndarray
    phi_dot: np.ndarray
    torque: np.ndarray
    impulse_limit: np.ndarray
    residual: np.ndarray
    eig_max_abs: np.ndarray
    eig_step_change: np.ndarray
    status: np.ndarray
    orbit: np.ndarray
    speed: np.ndarray
    impulse_per_distance: np.ndarray
    period: np.ndarray
    flight_fraction: np.ndarray

    COLUMNS = (
        'takeoff_angle',
        'takeoff_energy',
        'torque',
        'impulse_limit',
        'eig_max_abs',
        'status',
        'orbit',
        'phi_dot',
        'residual',
        'eig_step_change',
        'speed',
        'impulse_per_distance',
        'period',
        'flight_fraction',
    )

    def rows(self):
        """One dict per cell, angle-major: the fixed_points.csv rows (docs/design.md §6
        columns first)."""
        out = []
        for i, angle in enumerate(self.angles):
            for j, energy in enumerate(self.energies):
                row = dict(takeoff_angle=float(angle), takeoff_energy=float(energy))
                for name in self.COLUMNS[2:]:
                    value = getattr(self, name)[i, j]
                    row[name] = str(value) if name in ('status', 'orbit') else float(value)
                out.append(row)
        return out


def solve_cells(phi0, phi_dot0, params, classify=True, backend='numba'):
    """Fixed point, stability, status and cycle figures for flat arrays of take-off states."""
    p = params
    phi0 = np.asarray(phi0, dtype=float).ravel()
    w0 = np.asarray(phi_dot0, dtype=float).ravel()
    n = phi0.size
    sol = solve_fixed_points(phi0, w0, p, backend=backend)
    out = dict(
        torque=np.where(sol.converged, sol.torque, np.nan),
        impulse_limit=np.where(sol.converged, sol.impulse_limit, np.nan),
        residual=np.where(sol.converged, sol.residual, np.nan),
    )
    for name in (
        'eig_max_abs',
        'eig_step_change',
        'speed',
        'impulse_per_distance',
        'period',
        'flight_fraction',
    ):
        out[name] = np.full(n, np.nan)
    status = np.full(n, 'not_converged', dtype=object)
    status[~sol.bracketed] = 'no_fixed_point'
    status[~np.isfinite(w0)] = 'energy_below_posture'
    orbit = np.full(n, '', dtype=object)
    idx = np.flatnonzero(sol.converged)
    if idx.size:
        t, dz = sol.torque[idx], sol.impulse_limit[idx]
        st = fixed_point_stability(phi0[idx], w0[idx], t, dz, p, backend=backend)
        res = return_map(phi0[idx], w0[idx], t, dz, p, backend=backend)
        out['eig_max_abs'][idx] = st.eig_max_abs
        out['eig_step_change'][idx] = st.step_change
        out['speed'][idx] = res.distance / res.period
        out['impulse_per_distance'][idx] = dz / res.distance
        out['period'][idx] = res.period
        out['flight_fraction'][idx] = res.flight_time / res.period
        for k, c in enumerate(idx):
            if res.flags[k]:
                status[c] = flag_reason(res.flags[k])
            elif not np.isfinite(st.eig_max_abs[k]):
                status[c] = 'not_converged'
            else:
                status[c] = STATUS_STABLE if st.eig_max_abs[k] < 1.0 else STATUS_UNSTABLE
        orbit[idx[status[idx] == STATUS_STABLE]] = 'period-1'
        unstable = idx[status[idx] == STATUS_UNSTABLE]
        if classify and unstable.size:
            orbit[unstable] = classify_unstable(
                phi0[unstable],
                w0[unstable],
                out['torque'][unstable],
                out['impulse_limit'][unstable],
                p,
                backend=backend,
            )
    out['status'] = status
    out['orbit'] = orbit
    out['phi_dot'] = w0
    return out


def _solve_task(args):
    phi0, w0, params_dict, classify, backend = args
    return solve_cells(phi0, w0, MapParams(**params_dict), classify=classify, backend=backend)


def fixed_point_grid(
    angles,
    energies,
    params=None,
    processes=1,
    chunk_size=256,
    progress=False,
    classify=True,
    backend='numba',
):
    """Fixed points, stability and status on the grid angles x energies (1-D arrays).

    Cells are solved in chunks of `chunk_size` (each cell is independent: the impulse scan
    needs no neighbour guess), on `processes` workers: threads of this process with backend
    'numba' (the compiled search releases the GIL), a spawned multiprocessing pool with
    'numpy'. Chunks are interleaved so each has a similar mix of cells.
    """
    check_backend(backend)
    p = MapParams.default() if params is None else params
    angles = np.asarray(angles, dtype=float)
    energies = np.asarray(energies, dtype=float)
    shape = (len(angles), len(energies))
    angle_grid, energy_grid = np.meshgrid(angles, energies, indexing='ij')
    phi0 = angle_grid.ravel()
    w0 = takeoff_state(phi0, energy_grid.ravel(), p)
    # Interleave cells across chunks so every chunk has a similar mix of stance lengths.
    order = np.argsort(
        np.arange(phi0.size) % max(1, int(np.ceil(phi0.size / chunk_size))), kind='stable'
    )
    tasks = [
        (
            phi0[order[i : i + chunk_size]],
            w0[order[i : i + chunk_size]],
            p.as_dict(),
            classify,
            backend,
        )
        for i in range(0, phi0.size, chunk_size)
    ]
    results = _map_tasks(
        _solve_task, tasks, processes, progress, 'fixed points', threads=backend == 'numba'
    )
    flat = {}
    for key in results[0]:
        values = np.concatenate([r[key] for r in results])
        full = np.empty(phi0.size, dtype=values.dtype)
        full[order] = values
        flat[key] = full.reshape(shape)
    return FixedPointGrid(angles=angles, energies=energies, **flat)


def _map_tasks(func, tasks, processes, progress, label, threads=False):
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(tasks), desc=label, unit='chunk')
    results = []
    if processes > 1 and len(tasks) > 1 and threads:
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(processes) as pool:
            for out in pool.map(func, tasks):
                results.append(out)
                if bar:
                    bar.update()
    elif processes > 1 and len(tasks) > 1:
        import multiprocessing

        ctx = multiprocessing.get_context('spawn')
        with ctx.Pool(processes) as pool:
            for out in pool.imap(func, tasks):
                results.append(out)
                if bar:
                    bar.update()
    else:
        for t in tasks:
            results.append(func(t))
            if bar:
                bar.update()
    if bar:
        bar.close()
    return results
