"""Bounded Levenberg-Marquardt for the multiple-shooting problem, with its block structure.

ROS-free. The Jacobian of the identification is block-arrow shaped: each segment's residuals
depend on its own N_LOCAL (10) local parameters and on the G globals only. The normal equations are
solved by eliminating the local blocks (the Schur complement, as bundle adjustment does), so an
iteration costs nseg small 10×10 solves and one G×G solve however many segments there are, and
the same reduction gives the globals' covariance at the end:

    cov(globals) = s² (C − Σ_k B_kᵀ A_k⁻¹ B_k)⁻¹,
    A_k = J_Lkᵀ J_Lk,  B_k = J_Lkᵀ J_Gk,  C = Σ_k J_Gkᵀ J_Gk

Damping is Marquardt's (λ · diag of the normal matrix), the bounds are kept by clipping the
step (the globals only; the bounds are far from any sensible estimate, they only keep the
physics valid).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .model import FITTABLE, N_LOCAL, Blocks, Model


@dataclass
class Normal:
    """The reduced normal equations at one point."""

    A: np.ndarray  # (n, L, L)
    B: np.ndarray  # (n, L, G)
    C: np.ndarray  # (G, G)
    g_local: np.ndarray  # (n, L)
    g_global: np.ndarray  # (G,)


def normal_equations(model: Model, blocks: Blocks) -> Normal:
    """The normal equations; a segment's unused local parameters get an identity row."""
    n, L = model.n_seg, N_LOCAL
    G = blocks.JG[0].shape[1] if n else 0
    A = np.empty((n, L, L))
    B = np.empty((n, L, G))
    g_local = np.empty((n, L))
    C = np.zeros((G, G))
    g_global = np.zeros(G)
    for k in range(n):
        rk = blocks.r[model.res_off[k] : model.res_off[k + 1]]
        JL, JG = blocks.JL[k] * model.local_mask[k], blocks.JG[k]
        # a local the segment does not have, or one its data do not see (a touchdown delay
        # without a touchdown): an identity row, so its step is 0
        dead = ~model.local_mask[k] | ~np.any(JL != 0.0, axis=0)
        A[k] = JL.T @ JL + np.diag(dead * 1.0)
        B[k] = JL.T @ JG
        g_local[k] = JL.T @ rk
        C += JG.T @ JG
        g_global += JG.T @ rk
    return Normal(A, B, C, g_local, g_global)


def _damped(M: np.ndarray, lam: float) -> np.ndarray:
    d = np.diagonal(M, axis1=-2, axis2=-1)
    floor = 1e-12 * np.maximum(d.max(axis=-1, keepdims=True), 1e-300)
    D = lam * np.maximum(d, floor) + floor
    out = M.copy()
    idx = np.arange(M.shape[-1])
    out[..., idx, idx] += D
    return out


def step(normal: Normal, lam: float):
    """The damped Gauss-Newton step (dG (G,), dL (n, L))."""
    A = _damped(normal.A, lam)
    G = normal.C.shape[0]
    rhs = np.concatenate((normal.g_local[..., None], normal.B), axis=2)  # (n, L, 1 + G)
    sol = np.linalg.solve(A, rhs)
    Ainv_g, Ainv_B = sol[..., 0], sol[..., 1:]
    if G:
        S = _damped(normal.C, lam) - np.einsum('nlg,nlh->gh', normal.B, Ainv_B)
        r = -normal.g_global + np.einsum('nlg,nl->g', normal.B, Ainv_g)
        dG = np.linalg.lstsq(S, r, rcond=None)[0]
    else:
        dG = np.zeros(0)
    dL = -(Ainv_g + np.einsum('nlg,g->nl', Ainv_B, dG))
    return dG, dL


def reduced_information(normal: Normal) -> np.ndarray:
    """C − Σ B_kᵀ A_k⁻¹ B_k: the globals' information with every local block eliminated."""
    G = normal.C.shape[0]
    if not G:
        return np.zeros((0, 0))
    A = normal.A + 1e-12 * np.eye(N_LOCAL) * np.maximum(
        np.trace(normal.A, axis1=1, axis2=2)[:, None, None], 1e-300
    )
    Ainv_B = np.linalg.solve(A, normal.B)
    return normal.C - np.einsum('nlg,nlh->gh', normal.B, Ainv_B)


@dataclass
class Solution:
    values: dict
    local: np.ndarray
    cost: float
    iterations: int
    converged: bool
    blocks: Blocks
    normal: Normal
    history: list


def moved_globals(values: dict, dG: np.ndarray, fitted: list[str]) -> dict:
    """``values`` with the fitted globals moved by the step ``dG``, kept inside their bounds."""
    trial = dict(values)
    for i, name in enumerate(fitted):
        info = FITTABLE[name]
        trial[name] = float(np.clip(values[name] + dG[i], info.low, info.high))
    return trial


def levenberg_marquardt(
    model: Model,
    values: dict,
    local: np.ndarray,
    fitted: list[str],
    *,
    max_iter: int = 60,
    rtol: float = 1e-7,
    callback: Callable[[int, float], None] | None = None,
) -> Solution:
    """Minimise ½‖r‖² over the fitted globals and every segment's local parameters."""
    values = dict(values)
    local = np.array(local, float)
    lam = 1e-3
    blocks = model.blocks(values, local, fitted)
    cost = 0.5 * float(blocks.r @ blocks.r)
    history = [cost]
    converged = False
    it = 0
    for it in range(1, max_iter + 1):
        normal = normal_equations(model, blocks)
        accepted = False
        for _ in range(12):
            dG, dL = step(normal, lam)
            trial = moved_globals(values, dG, fitted)
            trial_local = model.clip_locals(local + dL)
            try:
                r = model.residual(trial, trial_local)
            except ValueError:  # parameters the physics refuses (e.g. a ≥ R): a smaller step
                lam *= 4.0
                continue
            new_cost = 0.5 * float(r @ r)
            if np.isfinite(new_cost) and new_cost < cost:
                accepted = True
                break
            lam *= 4.0
        if not accepted:
            converged = True  # no step lowers the cost: a minimum (to the model's resolution)
            break
        gain = (cost - new_cost) / max(cost, 1e-300)
        values, local, cost = trial, trial_local, new_cost
        history.append(cost)
        lam = max(lam / 3.0, 1e-9)
        if callback is not None:
            callback(it, cost)
        blocks = model.blocks(values, local, fitted)
        if gain < rtol:
            converged = True
            break
    normal = normal_equations(model, blocks)
    return Solution(values, local, cost, it, converged, blocks, normal, history)


def profiled(
    model: Model,
    values: dict,
    local: np.ndarray,
    fitted: list[str],
    *,
    max_iter: int = 15,
    inner_iter: int = 8,
    rtol: float = 1e-7,
    callback: Callable[[int, float], None] | None = None,
) -> Solution:
    """Levenberg-Marquardt on the globals with every segment's locals re-fitted at each trial
    (variable projection): the step is the joint one, but a trial is judged after its locals
    were re-fitted from the step's linear prediction. A hop makes the locals answer a change
    of the globals nonlinearly, so the joint method's linear update of them holds only for
    small steps and crawls along the valleys the profiled cost does not have."""
    values = dict(values)
    local = levenberg_marquardt(model, values, local, [], max_iter=inner_iter).local
    lam = 1e-3
    blocks = model.blocks(values, local, fitted)
    cost = 0.5 * float(blocks.r @ blocks.r)
    history = [cost]
    converged = False
    it = 0
    for it in range(1, max_iter + 1):
        normal = normal_equations(model, blocks)
        accepted = False
        for _ in range(8):
            dG, dL = step(normal, lam)
            trial = moved_globals(values, dG, fitted)
            try:
                inner = levenberg_marquardt(
                    model, trial, model.clip_locals(local + dL), [], max_iter=inner_iter
                )
            except ValueError:
                lam *= 4.0
                continue
            if np.isfinite(inner.cost) and inner.cost < cost:
                accepted = True
                break
            lam *= 4.0
        if not accepted:
            converged = True
            break
        gain = (cost - inner.cost) / max(cost, 1e-300)
        values, local, cost = trial, inner.local, inner.cost
        history.append(cost)
        lam = max(lam / 3.0, 1e-9)
        if callback is not None:
            callback(it, cost)
        blocks = model.blocks(values, local, fitted)
        if gain < rtol:
            converged = True
            break
    normal = normal_equations(model, blocks)
    return Solution(values, local, cost, it, converged, blocks, normal, history)


def cluster_scores(
    model: Model, blocks: Blocks, normal: Normal, clusters: np.ndarray
) -> np.ndarray:
    """Each cluster's score on the globals with its segments' locals eliminated:
    u_c = Σ_{k in c} (J_Gk − J_Lk A_k⁻¹ B_k)ᵀ r_k, for a cluster-robust covariance."""
    G = normal.C.shape[0]
    Ainv_B = np.linalg.solve(normal.A, normal.B)  # (n, L, G)
    labels, index = np.unique(clusters, return_inverse=True)
    U = np.zeros((len(labels), G))
    for k in range(model.n_seg):
        rk = blocks.r[model.res_off[k] : model.res_off[k + 1]]
        JL = blocks.JL[k] * model.local_mask[k]
        proj = blocks.JG[k] - JL @ Ainv_B[k]
        U[index[k]] += proj.T @ rk
    return U
