"""The rolling (stance) state of the foot, to start or check the simulator with.

The closed forms of the stance phase (paper eq 15, J_C, the take-off energy, and their form
for any strictly convex foot) have one home: ``robbit_analysis.theory.return_map``
(stance_acceleration, contact_inertia, takeoff_energy), with the compiled return map checked
against it bit for bit.
"""

from __future__ import annotations

import numpy as np

from .params import RobotParams


def rolling_state(params: RobotParams, phi, phi_dot):
    """Full (q, u) of the body rolling without slip at (φ, φ̇): x = 0, flywheel at rest.

    Returns two (4,) arrays (or (n, 4) for array input). Contact velocity is zero:
    ẋ = σ_y φ̇, ẏ = −σ_x φ̇ with σ from eq 10 (or the foot's contact function,
    `RobotParams.shape`).
    """
    phi = np.asarray(phi, dtype=float)
    phi_dot = np.asarray(phi_dot, dtype=float)
    sx, sy = params.foot().support(np.sin(phi), np.cos(phi))
    zero = np.zeros(np.broadcast(phi, phi_dot).shape)
    q = np.stack([zero, -sy + zero, phi + zero, zero], axis=-1)
    u = np.stack([sy * phi_dot, -sx * phi_dot, phi_dot + zero, zero], axis=-1)
    return q, u
