"""Closed forms of the stance phase (paper eq 15, and its form for any strictly convex foot)
and the take-off energy.

These are for analyses (fixed points, sweeps, reports) and for checking the simulator; the
simulator itself never uses them. The disc keeps eq 15's closed forms; another foot
(`RobotParams.shape`, e.g. an ellipse) uses its contact function σ and radius of curvature ρ
(docs/model.md): J_C = m |σ|² + I_S, φ̈ = −(T − m g σ_x − m σ_x ρ φ̇²) / J_C.
"""

from __future__ import annotations

import numpy as np

from .params import RobotParams


def _foot(params: RobotParams, phi):
    """(σ_x, σ_y, ρ) of a foot other than the disc at φ, or None for the disc."""
    foot = params.foot()
    if foot.kind == 'disc':
        return None
    s, c = np.sin(phi), np.cos(phi)
    sx, sy = foot.support(s, c)
    return sx, sy, foot.curvature_radius(s, c)


def stance_inertia(params: RobotParams, phi):
    """J_C(φ) = m R² + m a² + I_S − 2 m R a cos φ [kg·m²], inertia about the contact point
    (any foot: m |σ(φ)|² + I_S)."""
    m, R, a = params.mass, params.radius, params.eccentricity
    geometry = _foot(params, phi)
    if geometry is not None:
        sx, sy, _ = geometry
        return m * (sx * sx + sy * sy) + params.body_inertia
    return m * R * R + m * a * a + params.body_inertia - 2.0 * m * R * a * np.cos(phi)


def stance_acceleration(params: RobotParams, phi, phi_dot, torque):
    """φ̈ [rad/s²] of eq 15 while rolling without slip; torque [N·m] on the flywheel."""
    m, R, a, g = params.mass, params.radius, params.eccentricity, params.gravity
    geometry = _foot(params, phi)
    if geometry is not None:
        sx, _, rho = geometry
        return -(torque - m * g * sx - m * sx * rho * phi_dot * phi_dot) / stance_inertia(
            params, phi
        )
    s = np.sin(phi)
    return -(torque + m * g * a * s + m * a * R * phi_dot * phi_dot * s) / stance_inertia(
        params, phi
    )


def rolling_state(params: RobotParams, phi, phi_dot):
    """Full (q, u) of the body rolling without slip at (φ, φ̇): x = 0, flywheel at rest.

    Returns two (4,) arrays (or (n, 4) for array input). Contact velocity is zero:
    ẋ = σ_y φ̇, ẏ = −σ_x φ̇ with σ from eq 10 (or the foot's contact function).
    """
    phi = np.asarray(phi, dtype=float)
    phi_dot = np.asarray(phi_dot, dtype=float)
    sx, sy = params.foot().support(np.sin(phi), np.cos(phi))
    zero = np.zeros(np.broadcast(phi, phi_dot).shape)
    q = np.stack([zero, -sy + zero, phi + zero, zero], axis=-1)
    u = np.stack([sy * phi_dot, -sx * phi_dot, phi_dot + zero, zero], axis=-1)
    return q, u


def takeoff_energy(params: RobotParams, phi, phi_dot):
    """Rolling body energy [J] (DESIGN §2, the Fig 4/5 axis): ½ J_C φ̇² + m g a (1 − cos φ)
    (any foot: the potential m g (−σ_y(φ) − rest height)).

    The flywheel is excluded; potential measured from the rest posture.
    """
    m, a, g = params.mass, params.eccentricity, params.gravity
    kinetic = 0.5 * stance_inertia(params, phi) * phi_dot * phi_dot
    geometry = _foot(params, phi)
    if geometry is not None:
        return kinetic + m * g * (-geometry[1] - params.rest_height)
    return kinetic + m * g * a * (1.0 - np.cos(phi))
