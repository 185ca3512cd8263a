"""The identification: recordings in, parameter estimates with intervals out. ROS-free.

The hop fit (`fit_hops`, docs/identification.md):

1. Every segment's initial state alone, at the configuration's parameters, on a short horizon
   first (`Model.set_horizon`), with the whole state free.
2. Globals and locals together (Levenberg-Marquardt on the block structure), still with the
   whole state free: the rough phase, from parameters maybe 20 % off.
3. Stances as rolling states (no slide at a segment's start), then variable projection: each
   trial of the globals is judged with every segment's state re-fitted (`solver.profiled`).
4. Segments still far off (caught in another local minimum of their hop) start again from
   their measured state at the new globals; the fit repeats if any got better.
5. Each channel's noise level (mocap x, y, φ; encoder θ) from the residuals, robustly;
   segments whose fit stays out of line (cost per residual > OUTLIER × the median) are left
   out and counted; the fit is polished.

Then (`identify`): intervals from cov = s² (reduced information)⁻¹ with Student-t quantiles; a
direction whose relative information is below IDENTIFIABLE of the largest cannot be told from
the data: a parameter along it is held at its configuration value (masses first: a scale
weighs them), the fit repeated without it, and the combination that is determined reported.
The servo's travel time is fitted apart (`brake_delay`): the lock instants are measured.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
import math
import time

import numpy as np
from scipy import stats

from robbit_sim.sim_params import robot_params_from

from . import brake_delay
from .hops import Segments, build_segments
from .model import FITTABLE, LATENCY, Model
from .recording import Recording, RecordingError
from .solver import (
    Solution,
    cluster_scores,
    levenberg_marquardt,
    profiled,
    reduced_information,
)

DEFAULT_FIT = (
    'physics.body_inertia',
    'physics.flywheel_inertia',
    'physics.eccentricity',
    'physics.friction',
    'epos2.torque_constant',
    LATENCY,
    brake_delay.TRAVEL,
)
FITTABLE_NAMES = (*FITTABLE, brake_delay.TRAVEL)
ALIASES = {'servo_travel_time': brake_delay.TRAVEL, 'mocap_latency': LATENCY}
OUTLIER = 4.0  # a segment whose cost per residual exceeds this × the median is left out
MAX_ROUNDS = 4  # rounds of other starts for the segments (fit_hops)
IDENTIFIABLE = 1e-7  # smallest eigenvalue ratio of the relative information counted as known
MIN_HOPS = 3
# Which parameter of a direction the data cannot fix is held first: a scale weighs masses.
HOLD_ORDER = (
    'physics.flywheel_mass',
    'physics.body_mass',
    'physics.gravity',
    'physics.radius',
    'epos2.torque_constant',
)


@dataclass
class Estimate:
    """One parameter of the report."""

    name: str
    estimate: float
    ci95: tuple[float, float] | None
    identifiable: bool
    fixed: bool
    start: float  # the configuration's value
    unit: str = ''
    text: str = ''
    note: str = ''
    ci95_classic: tuple[float, float] | None = None  # s²(JᵀJ)⁻¹, white residuals


@dataclass
class Result:
    """What `identify` found (report.py turns it into the JSON, YAML, plots)."""

    parameters: dict[str, Estimate]
    residual_rms: dict[str, float]
    hops_used: int
    hops_found: int
    segments_used: int
    segments_left_out: int
    correlation: np.ndarray | None
    correlated: list[str]
    combinations: list[dict]
    friction_demand: float
    slip_pieces: int
    dof: int
    s2: float
    model: Model
    local: np.ndarray
    values: dict
    start_values: dict
    start_local: np.ndarray
    before_local: np.ndarray  # the locals fitted at the starting parameters (rolling)
    brake: brake_delay.BrakeDelay | None
    seconds: float
    stages: list = field(default_factory=list)


def canonical(names) -> list[str]:
    """--fit names with their aliases resolved; ValueError naming an unknown one."""
    out = []
    for name in names:
        name = ALIASES.get(name.strip(), name.strip())
        if name not in FITTABLE_NAMES:
            raise ValueError(
                f'cannot fit {name!r}; fittable: {", ".join(FITTABLE_NAMES)} '
                f'(aliases: {", ".join(f"{a}={b}" for a, b in ALIASES.items())})'
            )
        if name not in out:
            out.append(name)
    return out


def check_recordings(recs: list[Recording]) -> None:
    """RecordingError naming what a recording lacks for the fit."""
    for rec in recs:
        if len(rec.pose_t) < 50:
            raise RecordingError(
                f'{rec.source}: no mocap poses ({len(rec.pose_t)} on mocap/pose): the fit '
                "compares the robot's motion with the model's; record mocap/pose, or give "
                'the Motive export with --mocap-csv'
            )
        if not len(rec.engage_times()) and not len(rec.brake_t):
            raise RecordingError(
                f'{rec.source}: no brake in the run (no engage width on hw/servo/command, '
                'nothing on brake/events): the fit goes hop by hop, from the brake locks'
            )


def segment_costs(model: Model, values: dict, local: np.ndarray) -> np.ndarray:
    """Each segment's cost per residual (1 ≈ its data's noise)."""
    r = model.residual(values, local)
    c = np.add.reduceat(r * r, model.res_off[:-1]) if model.n_seg else np.zeros(0)
    return 0.5 * c / np.maximum(model.res_len, 1) * 2.0


def fresh_locals(model: Model, values: dict, state0: np.ndarray) -> np.ndarray:
    """Every segment's locals fitted from its measured starting state at ``values``."""
    local = np.array(state0, float)
    if model.rolling.any():
        local = model.convert_locals(local, values, True)
    for horizon in (0.01, None):
        model.set_horizon(horizon)
        local = levenberg_marquardt(model, values, local, [], max_iter=15, rtol=1e-6).local
    model.set_horizon(None)
    return local


def _robust_sigma(model: Model, r: np.ndarray) -> None:
    """Each channel's noise level from its weighted residuals (1.4826 · MAD)."""
    for c in range(4):
        rc = r[model.channel == c]
        if len(rc) > 10:
            scale = 1.4826 * float(np.median(np.abs(rc - np.median(rc))))
            if scale > 0.0:
                model.sigma[c] *= scale


Progress = Callable[[str, float], None]


def fit_hops(model: Model, start: dict, fitted: list[str], state0, say: Progress):
    """Steps 1-4 of the module docstring on ``model``'s segments: (solution, the locals fitted
    at the starting parameters, in the rolling parametrisation: the 'before' of the plots)."""
    n2 = model.n_res / 2.0
    model.use_rolling(False)
    local = fresh_locals(model, start, state0)
    before = model.convert_locals(local, start, True)
    say('each hop alone', 0.5 * float(np.sum(model.residual(start, local) ** 2)) / n2)
    sol = levenberg_marquardt(model, start, local, fitted, max_iter=15, rtol=1e-6)
    say('all together', sol.cost / n2)
    model.use_rolling(True)
    local = model.convert_locals(sol.local, sol.values, True)
    sol = levenberg_marquardt(model, sol.values, local, fitted, max_iter=8, rtol=1e-6)
    sol = profiled(model, sol.values, sol.local, fitted, max_iter=8, inner_iter=3)
    say('rolling stances, profiled', sol.cost / n2)
    for _ in range(MAX_ROUNDS):
        # every segment tries two other starts: its measured state fitted afresh at the new
        # globals, and the end of the segment before it; the best of the three stays
        costs = segment_costs(model, sol.values, sol.local)
        local = sol.local.copy()
        replaced = 0
        for candidate in (
            fresh_locals(model, sol.values, state0),
            levenberg_marquardt(
                model, sol.values, model.chained(sol.values, sol.local), [], max_iter=10
            ).local,
        ):
            c = segment_costs(model, sol.values, candidate)
            better = c < costs * (1.0 - 1e-6) - 1e-9
            local[better] = candidate[better]
            costs[better] = c[better]
            replaced += int(better.sum())
        if not replaced:
            break
        before_cost = sol.cost
        sol = profiled(model, sol.values, local, fitted, max_iter=6, inner_iter=3)
        say(f'{replaced} segment start(s) improved', sol.cost / n2)
        if before_cost - sol.cost < 1e-4 * before_cost:
            break
    return sol, before


@dataclass
class Covariance:
    """The globals' covariance two ways, and what the eigen-analysis needs."""

    classic: np.ndarray  # s² (reduced information)⁻¹
    robust: np.ndarray  # hop-cluster sandwich
    dof: int  # residual degrees of freedom (classic)
    clusters: int  # hops (robust: Student-t with clusters − G dof)
    s2: float
    eigenvalues: np.ndarray  # of the relative information
    eigenvectors: np.ndarray


def covariance(model: Model, sol: Solution, fitted: list[str]) -> Covariance:
    """cov = s² (C − Σ B_kᵀ A_k⁻¹ B_k)⁻¹ (classic) and the cluster-robust (sandwich) estimate
    H⁻¹ (Σ_c u_c u_cᵀ) H⁻¹ c/(c−1) with the hops as clusters, u_c the hop's score with its
    segments' states eliminated. Residuals within a hop are not independent (a touchdown or
    a lock a little off leaves its mark on the rest of the hop, and each hop's states are
    estimated from its own noisy data), so the classic interval is too narrow. Neither is
    wide enough yet: over 20 closed-loop runs with known truth the classic intervals held it
    in 55 %, the robust ones in 66 % of cases (docs/identification.md, "Targets")."""
    n_local = int(model.local_mask.sum())
    dof = max(model.n_res - len(fitted) - n_local, 1)
    s2 = 2.0 * sol.cost / dof
    clusters = len(np.unique(model.seg.lock_index))
    if not fitted:
        empty = np.zeros((0, 0))
        return Covariance(empty, empty, dof, clusters, s2, np.zeros(0), empty)
    F = reduced_information(sol.normal)
    scale = np.array([1e-3 if n == LATENCY else max(abs(sol.values[n]), 1e-12) for n in fitted])
    w, v = np.linalg.eigh(F * np.outer(scale, scale))
    Finv = np.linalg.pinv(F)
    U = cluster_scores(model, sol.blocks, sol.normal, model.seg.lock_index)
    c = len(U)
    robust = Finv @ (U.T @ U) @ Finv * (c / max(c - 1, 1))
    return Covariance(Finv * s2, robust, dof, c, s2, w, v)


def _null_directions(w, v, fitted, values) -> list[dict]:
    """The directions the data cannot fix, each with the parameters along it."""
    out = []
    top = max(float(w.max()), 1e-300) if len(w) else 1.0
    for i in np.flatnonzero(w < IDENTIFIABLE * top):
        vec = v[:, i] / np.max(np.abs(v[:, i]))
        along = [fitted[j] for j in np.flatnonzero(np.abs(vec) > 0.1)]
        out.append(
            {
                'parameters': along,
                'direction': {
                    fitted[j]: round(float(vec[j]), 3)
                    for j in range(len(fitted))
                    if abs(vec[j]) > 0.1
                },
                'eigenvalue_ratio': float(w[i] / top),
            }
        )
    return out


def _describe(direction: dict, values: dict) -> str:
    """Words for a direction (relative units) the data cannot fix."""
    names = list(direction['direction'])
    masses = {'physics.body_mass', 'physics.flywheel_mass'}
    if set(names) == masses:
        total = values['physics.body_mass'] + values['physics.flywheel_mass']
        return (
            'only the sum physics.body_mass + physics.flywheel_mass moves the robot '
            f'(mass_model total): {total:.4g} kg'
        )
    signs = {np.sign(x) for x in direction['direction'].values()}
    if len(signs) == 1:
        return (
            'scaling ' + ', '.join(names) + ' together leaves the motion as it is: the data '
            'fix their ratios, not their size'
        )
    return (
        'moving '
        + ', '.join(f'{n} ({x:+g})' for n, x in direction['direction'].items())
        + (' together (relative units) leaves the motion as it is')
    )


def identify(
    recs: list[Recording],
    fit: list[str] | None = None,
    *,
    frame_phase: float | None = 0.0,
    progress: Progress | None = None,
) -> Result:
    """Fit the sim's parameters to the recordings (module docstring)."""
    t_start = time.perf_counter()
    stages: list = []

    def say(stage: str, cost: float) -> None:
        stages.append(
            {'stage': stage, 'cost_per_residual': cost, 'at': time.perf_counter() - t_start}
        )
        if progress is not None:
            progress(stage, cost)

    check_recordings(recs)
    sim = recs[0].sim
    fit = canonical(DEFAULT_FIT if fit is None else fit)
    params = robot_params_from(sim)
    segs = build_segments(
        recs, params.dt, float(sim['control_period']),
        float(sim['epos2.current_time_constant']), params.dt, params.foot(),
    )  # fmt: skip
    if segs.hops < MIN_HOPS:
        raise RecordingError(
            f'{", ".join(r.source for r in recs)}: only {segs.hops} hop(s) could be cut from '
            f'the run ({len(segs.locks)} lock(s) on the encoder); the fit needs at least '
            f'{MIN_HOPS}: record longer (docs/identification.md)'
        )
    start = {n: float(sim[n]) for n in FITTABLE if n != LATENCY}
    start[LATENCY] = 0.0
    glob = [n for n in fit if n in FITTABLE]
    model = Model(segs, sim, glob, start)
    sol, before_local = fit_hops(model, start, glob, segs.state0, say)
    # noise levels, outliers
    _robust_sigma(model, sol.blocks.r)
    costs = segment_costs(model, sol.values, sol.local)
    keep = np.flatnonzero(costs <= OUTLIER * np.median(costs))
    left_out = model.n_seg - len(keep)
    if left_out:
        sigma = model.sigma.copy()
        model.close()
        segs = segs.subset(keep)
        model = Model(segs, sim, glob, sol.values)
        model.sigma = sigma
        model.use_rolling(True)
        local = sol.local[keep]
        before_local = before_local[keep]
    else:
        local = sol.local
    sol = profiled(model, sol.values, local, glob, max_iter=4, inner_iter=3)
    say(
        'noise levels from the residuals'
        + (f', {left_out} segment(s) left out' if left_out else ''),
        sol.cost / (model.n_res / 2),
    )
    # what the data cannot fix: hold it, fit the rest again
    held: dict[str, str] = {}
    combinations: list[dict] = []
    cov = covariance(model, sol, glob)
    for _ in range(len(glob)):
        nulls = _null_directions(cov.eigenvalues, cov.eigenvectors, glob, sol.values)
        if not nulls:
            break
        direction = nulls[0]
        along = direction['parameters']
        hold = next((n for n in HOLD_ORDER if n in along), None) or max(
            along, key=lambda n: abs(direction['direction'][n])
        )
        text = _describe(direction, sol.values)
        combinations.append({**direction, 'held': hold, 'text': text})
        for name in along:
            held.setdefault(name, text) if name == hold else None
        glob = [n for n in glob if n != hold]
        values = dict(sol.values)
        values[hold] = start[hold]
        model.fitted = glob
        sol = profiled(model, values, sol.local, glob, max_iter=8)
        cov = covariance(model, sol, glob)
    tq = float(stats.t.ppf(0.975, max(cov.clusters - len(glob), 1)))
    tq_classic = float(stats.t.ppf(0.975, cov.dof))
    estimates: dict[str, Estimate] = {}
    for name, info in FITTABLE.items():
        if name in glob:
            i = glob.index(name)
            half = tq * math.sqrt(max(float(cov.robust[i, i]), 0.0))
            classic = tq_classic * math.sqrt(max(float(cov.classic[i, i]), 0.0))
            est = float(sol.values[name])
            estimates[name] = Estimate(
                name, est, (est - half, est + half), True, False, start[name], info.unit,
                info.text, ci95_classic=(est - classic, est + classic),
            )  # fmt: skip
        elif name in held:
            estimates[name] = Estimate(
                name, start[name], None, False, False, start[name], info.unit, info.text,
                'not identifiable: ' + held[name] + f'; held at {start[name]:g}',
            )  # fmt: skip
        elif name in fit:  # asked for but dropped without a null direction of its own
            estimates[name] = Estimate(
                name, start[name], None, False, False, start[name], info.unit, info.text
            )
        elif info.kind != 'latency':
            estimates[name] = Estimate(
                name, start[name], None, True, True, start[name], info.unit, info.text
            )
    info = sol.blocks.info
    demand = float(info[0].max()) if info.size else 0.0
    slips = int(info[1].sum()) if info.size else 0
    if 'physics.friction' in estimates and not estimates['physics.friction'].fixed:
        e = estimates['physics.friction']
        if slips == 0:
            e.identifiable, e.ci95 = False, None
            e.estimate = start['physics.friction']
            e.note = (
                'not identifiable: the robot never slid in this run (the motion needed '
                f'|Λt/Λn| up to {demand:.3f}); any friction above that fits; held at '
                f'{start["physics.friction"]:g}'
            )
    brake = None
    if brake_delay.TRAVEL in fit:
        brake = brake_delay.fit_brake_delay(recs, segs, sol.local, sim, frame_phase)
        estimates.update(brake.estimates(sim))
    else:
        estimates[brake_delay.TRAVEL] = Estimate(
            brake_delay.TRAVEL, float(sim[brake_delay.TRAVEL]), None, True, True,
            float(sim[brake_delay.TRAVEL]), 'deg/s', 'servo horn speed',
        )  # fmt: skip
    raw = sol.blocks.r * model.sigma[model.channel]
    rms = {
        cname: float(np.sqrt(np.mean(raw[model.channel == c] ** 2)))
        for c, cname in enumerate(('x', 'y', 'phi', 'theta'))
    }
    d = np.sqrt(np.maximum(np.diag(cov.robust), 1e-300)) if len(glob) else np.zeros(0)
    return Result(
        parameters=estimates,
        residual_rms=rms,
        hops_used=segs.hops,
        hops_found=len(segs.locks),
        segments_used=model.n_seg,
        segments_left_out=left_out,
        correlation=cov.robust / np.outer(d, d) if len(glob) else None,
        correlated=list(glob),
        combinations=combinations,
        friction_demand=demand,
        slip_pieces=slips,
        dof=cov.dof,
        s2=cov.s2,
        model=model,
        local=sol.local,
        values=dict(sol.values),
        start_values=start,
        start_local=segs.state0,
        before_local=before_local,
        brake=brake,
        seconds=time.perf_counter() - t_start,
        stages=stages,
    )


def hop_residuals(recs: list[Recording], values: dict, sim: dict | None = None) -> dict:
    """Per-hop residual RMS of x [m] and φ [rad] of the model at ``values`` (globals held),
    each segment's state fitted: how well a parameter set predicts a run it was not fitted on.
    """
    sim = dict(sim or recs[0].sim)
    params = robot_params_from(sim)
    segs: Segments = build_segments(
        recs, params.dt, float(sim['control_period']),
        float(sim['epos2.current_time_constant']), params.dt, params.foot(),
    )  # fmt: skip
    model = Model(segs, sim, [], values)
    model.sigma = np.array([2e-4, 2e-4, 1.75e-3, 4e-4])
    model.use_rolling(True)
    local = fresh_locals(model, values, segs.state0)
    local = levenberg_marquardt(model, values, local, [], max_iter=20).local
    pose, _enc, _info = model.simulate(values, local)
    err = pose - segs.pose
    x_rms, phi_rms = [], []
    for kk in range(segs.n):
        sl = segs.pose_slice(kk)
        x_rms.append(float(np.sqrt(np.mean(err[0, sl] ** 2))))
        phi_rms.append(float(np.sqrt(np.mean(err[2, sl] ** 2))))
    model.close()
    return {
        'x_rms': float(np.sqrt(np.mean(err[0] ** 2))),
        'phi_rms': float(np.sqrt(np.mean(err[2] ** 2))),
        'x_rms_median_segment': float(np.median(x_rms)),
        'phi_rms_median_segment': float(np.median(phi_rms)),
        'segments': segs.n,
    }
