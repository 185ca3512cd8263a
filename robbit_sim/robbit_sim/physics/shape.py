"""Foot shapes: where the lowest point of the body is, seen from the centre of mass.

The simulator needs one thing from a shape: the contact function σ(φ), the vector from the CoM
to the point of the body that is lowest at attitude φ (paper eq 1, eq 10 for the disc). The gap
is then g = y + σ_y(φ) and the contact Jacobians follow from σ alone (see `simulator.py`):
σ_y'(φ) = σ_x(φ) for any convex shape (the lowest point is a support point), so the gap's
gradient is the contact normal Jacobian. The rolling analyses (eq 15 and its generalisation in
docs/model.md) also need the radius of curvature ρ(φ) of the foot at the contact point: rolling
without slip moves the contact point along the body by ρ per radian, dσ/dφ = (−σ_y − ρ, σ_x).

Two shapes, both strictly convex (paper Fig 3): `OffCentredDisc` (radius R) and `Ellipse`
(semi-axes A along the body x axis, horizontal at rest, and B along the body y axis); in both
the CoM sits `eccentricity` a below the centre at φ = 0. `parse_shape('disc' | 'ellipse:A:B')`
builds one from the spec the CLIs and sim_node take.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np

SHAPE_KINDS = ('disc', 'ellipse')

# Gauss-Legendre rule of the ellipse's rolling distance (∫ k dφ over one stance). k is analytic
# in a strip |Im φ| < atanh(min(A, B) / max(A, B)) around the real axis, narrower the flatter
# the ellipse, so the interval is cut into panels no longer than that half-width / GAUSS_REACH
# each, 24 nodes per panel: < 1e-15 m against adaptive quadrature for axis ratios up to 4 over
# |Δφ| ≤ 2 rad (one panel for everything as round as 0.24 x 0.18 over a stance; 2 for the
# paper's 3:1 Fig 3 ellipses, where one panel was 2e-10 m off).
GAUSS_NODES, GAUSS_WEIGHTS = np.polynomial.legendre.leggauss(24)
GAUSS_REACH = 0.3  # a panel is at most (the strip half-width) / GAUSS_REACH long [rad]


def gauss_panel_length(semi_axis_x: float, semi_axis_y: float) -> float:
    """Longest panel [rad] of the rolling-distance rule for these semi-axes (inf: a circle)."""
    ratio = min(semi_axis_x, semi_axis_y) / max(semi_axis_x, semi_axis_y)
    if ratio >= 1.0:
        return math.inf
    return math.atanh(ratio) / GAUSS_REACH


def gauss_panel_count(span, panel_length: float):
    """Panels over an interval of |Δφ| = span [rad], at least 1 (a float; elementwise for an
    array). numpy ufuncs only: robbit_analysis' compiled return map jits this same function."""
    return np.maximum(1.0, np.ceil(np.abs(span) / panel_length))


class ContactShape(Protocol):
    """What the simulator and the return map ask of a foot shape. Angles in rad, lengths in m."""

    kind: str
    eccentricity: float

    def support(self, sin_phi, cos_phi):
        """σ = (σ_x, σ_y) [m] from the CoM to the lowest body point, given sin φ and cos φ."""
        ...

    def curvature_radius(self, sin_phi, cos_phi):
        """ρ [m]: radius of curvature of the foot at its lowest point."""
        ...

    def support_derivative(self, phi):
        """dσ/dφ [m/rad] at attitude φ (= (−σ_y − ρ, σ_x))."""
        ...

    def rest_height(self) -> float:
        """CoM height [m] at the rest posture φ = 0."""
        ...

    def lowest_support_y(self) -> float:
        """max over φ of σ_y [m] (< 0): the gap never exceeds y + this (flight bracket)."""
        ...

    def roll_distance(self, phi_start, phi_end):
        """CoM advance [m] rolling without slip from φ_start to φ_end: ∫ σ_y dφ."""
        ...

    def spec(self) -> str:
        """The `parse_shape` spec of this shape ('disc', 'ellipse:A:B')."""
        ...


class _Shape:
    def support_derivative(self, phi):
        phi = np.asarray(phi, dtype=float)
        s, c = np.sin(phi), np.cos(phi)
        sx, sy = self.support(s, c)
        return -sy - self.curvature_radius(s, c), sx

    def gap(self, y, phi):
        """Signed distance [m] of the lowest point above the ground: y + σ_y(φ)."""
        return y + self.support(np.sin(phi), np.cos(phi))[1]


class OffCentredDisc(_Shape):
    """Disc of radius R [m] whose CoM sits a [m] below the centre at φ = 0 (paper eq 10).

    σ(φ) = (−a sin φ, a cos φ − R), ρ = R; rolling without slip moves the CoM along a trochoid.
    """

    kind = 'disc'

    def __init__(self, radius: float, eccentricity: float) -> None:
        if not radius > eccentricity > 0.0:
            raise ValueError(
                f'need radius > eccentricity > 0, got radius={radius}, eccentricity={eccentricity}'
            )
        self.radius = float(radius)
        self.eccentricity = float(eccentricity)

    @property
    def semi_axes(self) -> tuple[float, float]:
        return self.radius, self.radius

    def support(self, sin_phi, cos_phi):
        a = self.eccentricity
        return -a * sin_phi, a * cos_phi - self.radius

    def curvature_radius(self, sin_phi, cos_phi):
        return self.radius + 0.0 * sin_phi

    def support_derivative(self, phi):
        a = self.eccentricity
        return -a * np.cos(phi), -a * np.sin(phi)

    def rest_height(self) -> float:
        return self.radius - self.eccentricity

    def lowest_support_y(self) -> float:
        return self.eccentricity - self.radius

    def roll_distance(self, phi_start, phi_end):
        a, r = self.eccentricity, self.radius
        return a * (np.sin(phi_end) - np.sin(phi_start)) - r * (phi_end - phi_start)

    def gap(self, y, phi):
        """Signed distance [m] of the lowest point above the ground: y + a cos φ − R."""
        return y + self.eccentricity * np.cos(phi) - self.radius

    def spec(self) -> str:
        return 'disc'

    def __repr__(self) -> str:
        return f'OffCentredDisc(radius={self.radius}, eccentricity={self.eccentricity})'


class Ellipse(_Shape):
    """Ellipse with semi-axes A (body x, horizontal at rest) and B (body y) [m]; the CoM sits
    a [m] below the centre at φ = 0 (on the B axis).

    With k(φ) = √(A² sin²φ + B² cos²φ) (the support value of the rotated ellipse in −y):
    σ(φ) = (−a sin φ + (B² − A²) sin φ cos φ / k, a cos φ − k), ρ(φ) = A² B² / k³.
    A = B = R is the disc to round-off. Needs B > a > 0 (CoM inside) and A² > B (B − a)
    (the rest posture φ = 0 is a potential minimum, as the simulator starts there).
    """

    kind = 'ellipse'

    def __init__(self, semi_axis_x: float, semi_axis_y: float, eccentricity: float) -> None:
        A, B, a = float(semi_axis_x), float(semi_axis_y), float(eccentricity)
        if not (math.isfinite(A) and A > 0.0 and math.isfinite(B) and B > a > 0.0):
            raise ValueError(
                f'need semi-axes A > 0 and B > eccentricity > 0, got A={A}, B={B}, '
                f'eccentricity={a}'
            )
        if B * (B - a) >= A * A:
            raise ValueError(
                f'ellipse A={A}, B={B} with eccentricity {a}: the rest posture is unstable '
                f'(need A^2 > B (B - a), i.e. A > {math.sqrt(B * (B - a)):.4g} m)'
            )
        self.semi_axis_x, self.semi_axis_y, self.eccentricity = A, B, a
        self.a2, self.b2 = A * A, B * B

    @property
    def semi_axes(self) -> tuple[float, float]:
        return self.semi_axis_x, self.semi_axis_y

    def _k(self, sin_phi, cos_phi):
        return np.sqrt(self.a2 * (sin_phi * sin_phi) + self.b2 * (cos_phi * cos_phi))

    def support(self, sin_phi, cos_phi):
        a = self.eccentricity
        k = self._k(sin_phi, cos_phi)
        return (
            -a * sin_phi + (self.b2 - self.a2) * sin_phi * cos_phi / k,
            a * cos_phi - k,
        )

    def curvature_radius(self, sin_phi, cos_phi):
        k = self._k(sin_phi, cos_phi)
        return self.a2 * self.b2 / (k * k * k)

    def rest_height(self) -> float:
        return self.semi_axis_y - self.eccentricity

    def lowest_support_y(self) -> float:
        return self.eccentricity - min(self.semi_axis_x, self.semi_axis_y)

    def roll_distance(self, phi_start, phi_end):
        phi_start, phi_end = np.broadcast_arrays(
            np.asarray(phi_start, dtype=float), np.asarray(phi_end, dtype=float)
        )
        start, end = phi_start.ravel(), phi_end.ravel()
        panel_length = gauss_panel_length(self.semi_axis_x, self.semi_axis_y)
        panels = gauss_panel_count(end - start, panel_length).astype(np.int64)
        arc = np.empty(start.shape)
        for m in np.unique(panels):
            sel = panels == m
            arc[sel] = self._arc(start[sel], end[sel], int(m))
        a = self.eccentricity
        return a * (np.sin(phi_end) - np.sin(phi_start)) - arc.reshape(phi_start.shape)

    def _arc(self, start, end, panels: int):
        """∫ k dφ from start to end, Gauss-Legendre on `panels` equal panels."""
        half = (end - start) / (2 * panels)
        total = np.zeros(start.shape)
        for j in range(panels):
            mid = start + (2 * j + 1) * half
            nodes = mid[:, None] + half[:, None] * GAUSS_NODES
            total += self._k(np.sin(nodes), np.cos(nodes)) @ GAUSS_WEIGHTS
        return half * total

    def spec(self) -> str:
        return f'ellipse:{self.semi_axis_x:g}:{self.semi_axis_y:g}'

    def __repr__(self) -> str:
        return (
            f'Ellipse(semi_axis_x={self.semi_axis_x}, semi_axis_y={self.semi_axis_y}, '
            f'eccentricity={self.eccentricity})'
        )


def check_shape_spec(spec: str) -> tuple[str, float, float]:
    """('disc', nan, nan) or ('ellipse', A, B) of a spec 'disc' | 'ellipse:A:B' [m].

    ValueError with the reason for anything else (semi-axes must be finite and > 0).
    """
    if not isinstance(spec, str):
        raise ValueError(f"shape must be 'disc' or 'ellipse:A:B', got {spec!r}")
    text = spec.strip()
    if text == 'disc':
        return 'disc', math.nan, math.nan
    parts = text.split(':')
    if parts[0] == 'ellipse' and len(parts) == 3:
        try:
            A, B = float(parts[1]), float(parts[2])
        except ValueError:
            A = B = math.nan
        if math.isfinite(A) and math.isfinite(B) and A > 0.0 and B > 0.0:
            return 'ellipse', A, B
    raise ValueError(
        f"shape must be 'disc' or 'ellipse:A:B' (A, B the semi-axes in m, > 0), got {spec!r}"
    )


def parse_shape(spec: str, radius: float, eccentricity: float):
    """The foot of a spec: 'disc' → OffCentredDisc(radius, eccentricity); 'ellipse:A:B' →
    Ellipse(A, B, eccentricity) (radius unused). ValueError with the reason if invalid."""
    kind, A, B = check_shape_spec(spec)
    if kind == 'disc':
        return OffCentredDisc(radius, eccentricity)
    return Ellipse(A, B, eccentricity)
