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
3. slip with c_t⁺ ≤ 0 (backward): Λ_t = +μ Λ_n, c_n⁺ = 0, valid if Λ_n ≥ 0 and c_t⁺ ≤ 0;
4. slip with c_t⁺ ≥ 0 (forward): Λ_t = −μ Λ_n, c_n⁺ = 0, valid if Λ_n ≥ 0 and c_t⁺ ≥ 0.

The first valid case is taken in this order: separation, stick, slip in the direction the
sticking impulse points to (friction saturates on the side it was asked for), then the other
slip. A solution always exists for a positive definite G. With large μ and strong
normal-tangential coupling more than one may exist (the impulse-level Painlevé ambiguity); the
order then prefers separation, then sticking: the choice that does not invent impulses.
Because the chosen impulse satisfies Λ_n c_n⁺ = 0 and Λ_t c_t⁺ ≤ 0, it never does positive
work (see docs/model.md, energy argument).

Batch evaluation: the stick and the preferred slip candidates are computed for the whole
batch with array arithmetic and np.where (no Python loop); only if some robot satisfies
neither is the other slip direction computed as well.
"""

from __future__ import annotations

import numpy as np

# Round-off slack for the slip-direction test of the rarely used second slip direction [m/s]:
# far below anything physical, far above the noise of contact velocities of order 1-10 m/s.
_VEL_TOL = 1e-12


def solve_contact(cn, ct, Gnn, Gnt, Gtt, mu, active, det=None):
    """Contact impulses for a batch of single contacts.

    cn, ct: free normal / tangential contact velocities [m/s], shape (n,).
    Gnn, Gnt, Gtt: Delassus entries [1/kg], scalars or (n,); det: Gnn·Gtt − Gnt² if the caller
    has it in a cheaper closed form. mu: friction coefficient (scalar ≥ 0).
    active: (n,) bool, gap closed.
    Returns (Ln, Lt, fallback): normal and tangential impulses [N·s] (zero where inactive)
    and None, or a bool mask of robots where no case passed its test (never expected; then
    the stick solution projected onto the friction cone is used).
    """
    free = (cn >= 0.0) | ~active  # case 1, separation (or the gap is open)
    if mu == 0.0:
        # frictionless: only the normal equation, Λ_n = max(−c_n / G_nn, 0)
        ln = np.where(free, 0.0, np.maximum(-cn / Gnn, 0.0))
        return ln, np.zeros_like(ln), None
    if det is None:
        det = Gnn * Gtt - Gnt * Gnt
    inv_det = 1.0 / det
    # case 2, stick; |Λ_t| ≤ μ Λ_n also gives Λ_n ≥ 0 (μ > 0)
    ln_st = (Gnt * ct - Gtt * cn) * inv_det
    lt_st = (Gnt * cn - Gnn * ct) * inv_det
    ok_st = np.abs(lt_st) <= mu * ln_st
    # preferred slip: Λ_t = s μ Λ_n with s the sign of the sticking Λ_t, and c_n⁺ = 0. On the
    # line c_n⁺ = 0 the tangential velocity is c_t⁺ = det·τ, τ the distance from the stick
    # point along (−G_nt, G_nn); the slip point lies at τ = (μ Λ_n,st − |Λ_t,st|)/(s·den),
    # den = G_nn + s μ G_nt. So where sticking fails and den > 0, Λ_n = −c_n/den ≥ 0 (c_n < 0)
    # and c_t⁺ has the sign −s: the case is valid exactly, no tolerance needed.
    smu = np.copysign(mu, lt_st)
    den = Gnn + smu * Gnt
    ok_sl = den > 0.0
    with np.errstate(divide='ignore', invalid='ignore'):
        ln_sl = -cn / den
    ln = np.where(ok_st, ln_st, ln_sl)
    lt = np.where(ok_st, lt_st, smu * ln_sl)
    unresolved = ~(free | ok_st | ok_sl)
    fallback = None
    if unresolved.any():
        # the other slip direction (only where the preferred cases failed)
        with np.errstate(divide='ignore', invalid='ignore'):
            ln_ot = cn / (smu * Gnt - Gnn)
            ct_ot = ct + (Gnt - smu * Gtt) * ln_ot
        ok_ot = unresolved & (ln_ot >= 0.0) & (smu * ct_ot >= -mu * _VEL_TOL)
        ln = np.where(ok_ot, ln_ot, ln)
        lt = np.where(ok_ot, -smu * ln_ot, lt)
        fallback = unresolved & ~ok_ot
        if not fallback.any():
            fallback = None
        else:
            # not expected: the stick solution projected onto the cone
            ln_fb = np.maximum(ln_st, 0.0)
            ln = np.where(fallback, ln_fb, ln)
            lt = np.where(fallback, np.clip(lt_st, -mu * ln_fb, mu * ln_fb), lt)
    # every case above lies exactly on or inside the cone; only the separation is left
    return np.where(free, 0.0, ln), np.where(free, 0.0, lt), fallback
