"""Foot shapes: where the lowest point of the body is, seen from the centre of mass.

The simulator needs one thing from a shape: the contact function σ(φ), the vector from the CoM
to the point of the body that is lowest at attitude φ (paper eq 1, eq 10 for the disc). The gap
is then g = y + σ_y(φ) and the contact Jacobians follow from σ alone (see `simulator.py`).
`support_derivative` (dσ/dφ) is offered for analyses of the rolling constraint (eq 15 type
derivations); a strictly convex shape such as an ellipse (paper Fig 3) only has to implement
the same three methods.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np


class ContactShape(Protocol):
    """What the simulator asks of a foot shape. Angles in rad, lengths in m."""

    def support(self, sin_phi: np.ndarray, cos_phi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """σ = (σ_x, σ_y) [m] from the CoM to the lowest body point, given sin φ and cos φ."""
        ...

    def support_derivative(self, phi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """dσ/dφ [m/rad] at attitude φ."""
        ...

    def rest_height(self) -> float:
        """CoM height [m] at the rest posture φ = 0."""
        ...


class OffCentredDisc:
    """Disc of radius R [m] whose CoM sits a [m] below the centre at φ = 0 (paper eq 10).

    σ(φ) = (−a sin φ, a cos φ − R); rolling without slip moves the CoM along a trochoid.
    """

    def __init__(self, radius: float, eccentricity: float) -> None:
        if not radius > eccentricity > 0.0:
            raise ValueError(
                f'need radius > eccentricity > 0, got radius={radius}, eccentricity={eccentricity}'
            )
        self.radius = float(radius)
        self.eccentricity = float(eccentricity)

    def support(self, sin_phi, cos_phi):
        a = self.eccentricity
        return -a * sin_phi, a * cos_phi - self.radius

    def support_derivative(self, phi):
        a = self.eccentricity
        return -a * np.cos(phi), -a * np.sin(phi)

    def rest_height(self) -> float:
        return self.radius - self.eccentricity

    def gap(self, y, phi):
        """Signed distance [m] of the lowest point above the ground: y + a cos φ − R."""
        return y + self.eccentricity * np.cos(phi) - self.radius
