"""Exact velocity-level solution of one planar contact with Coulomb friction and ε = 0.

For one contact the impulse problem is small enough to solve by enumeration instead of
iterating. With the free contact velocity c = (c_n, c_t) (what the contact point would do
without a contact impulse) and the Delassus matrix G = Wᵀ M⁻¹ W (2×2, symmetric positive
definite), the post-step contact velocity is c⁺ = c + G Λ and the laws are

- normal (unilateral, inelastic): Λ_n ≥ 0, c_n⁺ ≥ 0, Λ_n · c_n⁺ = 0;
- tangential (Coulomb): |Λ_t| ≤ μ Λ_n, and c_t⁺ ≠ 0 only with Λ_t = −μ Λ_n sign(c_t⁺).

Every solution is one of four cases, each a linear equation in closed form:

1. separation: Λ = 0, valid if c_n ≥ 0;
2. stick: c⁺ = 0, Λ = −G⁻¹ c, valid if Λ_n ≥ 0 and |Λ_t| ≤ μ Λ_n;
3. slip forward (c_t⁺ > 0): Λ_t = −μ Λ_n, c_n⁺ = 0, valid if Λ_n ≥ 0 and c_t⁺ ≥ 0;
4. slip backward (c_t⁺ < 0): Λ_t = +μ Λ_n, c_n⁺ = 0, valid if Λ_n ≥ 0 and c_t⁺ ≤ 0.

All four are computed for the whole batch and the first valid one in that order is taken
(np.where chain, no Python loop). A solution always exists for a positive definite G; with
large μ and strong normal-tangential coupling more than one may exist (the impulse-level
Painlevé ambiguity), and the order above then prefers separation, then sticking: the choice
that does not invent impulses. Because the chosen impulse satisfies Λ_n c_n⁺ = 0 and
Λ_t c_t⁺ ≤ 0, it never does positive work (see docs/model.md, energy argument).
"""

from __future__ import annotations

import numpy as np

# Round-off slack for the validity tests: impulses relative to their own size, velocities
# absolute [m/s]. Far below anything physical, far above double-precision noise.
_REL_TOL = 1e-12
_VEL_TOL = 1e-12


def solve_contact(cn, ct, Gnn, Gnt, Gtt, mu, active):
    """Contact impulses for a batch of single contacts.

    cn, ct: free normal / tangential contact velocities [m/s], shape (n,).
    Gnn, Gnt, Gtt: Delassus entries [1/kg], scalars or (n,).
    mu: friction coefficient (scalar ≥ 0). active: (n,) bool, gap closed.
    Returns (Ln, Lt, fallback): normal and tangential impulses [N·s] (zero where inactive)
    and a bool mask of robots where no case passed its test (never expected; then the stick
    solution projected onto the friction cone is used).
    """
    with np.errstate(divide='ignore', invalid='ignore'):
        det = Gnn * Gtt - Gnt * Gnt
        # case 2, stick
        ln_st = (Gnt * ct - Gtt * cn) / det
        lt_st = (Gnt * cn - Gnn * ct) / det
        tol_st = _REL_TOL * np.abs(ln_st)
        ok_st = (ln_st >= -tol_st) & (np.abs(lt_st) <= mu * ln_st + tol_st)
        # cases 3 and 4, slip with c_n⁺ = 0
        ln_fw = -cn / (Gnn - mu * Gnt)
        ok_fw = (ln_fw >= 0.0) & (ct + (Gnt - mu * Gtt) * ln_fw >= -_VEL_TOL)
        ln_bw = -cn / (Gnn + mu * Gnt)
        ok_bw = (ln_bw >= 0.0) & (ct + (Gnt + mu * Gtt) * ln_bw <= _VEL_TOL)
    # case 1, separation (also where the gap is open)
    free = (cn >= 0.0) | ~active

    ln = np.where(ok_bw, ln_bw, 0.0)
    lt = mu * ln
    ln = np.where(ok_fw, ln_fw, ln)
    lt = np.where(ok_fw, -mu * ln_fw, lt)
    ln = np.where(ok_st, ln_st, ln)
    lt = np.where(ok_st, lt_st, lt)

    fallback = ~(free | ok_st | ok_fw | ok_bw)
    if fallback.any():
        ln = np.where(fallback, ln_st, ln)
        lt = np.where(fallback, lt_st, lt)

    ln = np.where(free, 0.0, np.maximum(ln, 0.0))
    # round-off projection onto the cone (the stick test admits |Λ_t| ≤ μ Λ_n + tol)
    bound = mu * ln
    lt = np.where(free, 0.0, np.clip(lt, -bound, bound))
    return ln, lt, fallback
