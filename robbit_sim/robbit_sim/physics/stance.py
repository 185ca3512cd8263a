"""Closed forms of the stance phase of the off-centred disc (paper eq 15) and the take-off energy.

These are for analyses (fixed points, sweeps, reports) and for checking the simulator; the
simulator itself never uses them.
"""

from __future__ import annotations

import numpy as np

from .params import RobotParams


def stance_inertia(params: RobotParams, phi):
    """J_C(φ) = m R² + m a² + I_S − 2 m R a cos φ [kg·m²], inertia about the contact point."""
    m, R, a = params.mass, params.radius, params.eccentricity
    return m * R * R + m * a * a + params.body_inertia - 2.0 * m * R * a * np.cos(phi)


def stance_acceleration(params: RobotParams, phi, phi_dot, torque):
    """φ̈ [rad/s²] of eq 15 while rolling without slip; torque [N·m] on the flywheel."""
    m, R, a, g = params.mass, params.radius, params.eccentricity, params.gravity
    s = np.sin(phi)
    return -(torque + m * g * a * s + m * a * R * phi_dot * phi_dot * s) / stance_inertia(
        params, phi
    )


def rolling_state(params: RobotParams, phi, phi_dot):
    """Full (q, u) of the body rolling without slip at (φ, φ̇): x = 0, flywheel at rest.

    Returns two (4,) arrays (or (n, 4) for array input). Contact velocity is zero:
    ẋ = σ_y φ̇, ẏ = −σ_x φ̇ with σ from eq 10.
    """
    R, a = params.radius, params.eccentricity
    phi = np.asarray(phi, dtype=float)
    phi_dot = np.asarray(phi_dot, dtype=float)
    sx = -a * np.sin(phi)
    sy = a * np.cos(phi) - R
    zero = np.zeros(np.broadcast(phi, phi_dot).shape)
    q = np.stack([zero, -sy + zero, phi + zero, zero], axis=-1)
    u = np.stack([sy * phi_dot, -sx * phi_dot, phi_dot + zero, zero], axis=-1)
    return q, u


def takeoff_energy(params: RobotParams, phi, phi_dot):
    """Rolling body energy [J] (DESIGN §2, the Fig 4/5 axis): ½ J_C φ̇² + m g a (1 − cos φ).

    The flywheel is excluded; potential measured from the rest posture.
    """
    m, a, g = params.mass, params.eccentricity, params.gravity
    return 0.5 * stance_inertia(params, phi) * phi_dot * phi_dot + m * g * a * (1.0 - np.cos(phi))
