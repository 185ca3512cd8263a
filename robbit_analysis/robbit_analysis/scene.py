"""Where the parts of Robbit are, from one sample of its planar state (ROS-free, numpy).

Shared by the live Foxglove view (robbit_analysis.view) and the animated replay
(robbit_analysis.animate), so both draw the same robot. Planar paper coordinates: x forward,
y up [m], φ counter-clockwise [rad], φ = 0 with the CoM straight below the disc centre; the
ground is y = 0. The CoM sits `eccentricity` a [m] from the disc centre (sim
physics.eccentricity), so the centre is (x − a sin φ, y + a cos φ) (robbit_sim.physics.shape).

3D (Foxglove, z up): the planar pose maps like the mocap (robbit_sim.mocap_frames):
position (x, 0, y), body orientation a rotation by −φ about the world y axis.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np

DEFAULT_RADIUS = 0.2  # [m] sim physics.radius
DEFAULT_ECCENTRICITY = 0.1  # [m] sim physics.eccentricity
FLYWHEEL_RADIUS_FRACTION = 0.55  # flywheel drawn at this fraction of the disc radius


@dataclass(frozen=True)
class Geometry:
    """Disc radius R and eccentricity a [m]."""

    radius: float = DEFAULT_RADIUS
    eccentricity: float = DEFAULT_ECCENTRICITY

    def __post_init__(self):
        if not (math.isfinite(self.radius) and math.isfinite(self.eccentricity)):
            raise ValueError('radius and eccentricity must be finite')
        if not self.radius > self.eccentricity > 0.0:
            raise ValueError(
                f'need radius > eccentricity > 0, got {self.radius} m and {self.eccentricity} m'
            )

    @classmethod
    def from_run_parameters(cls, parameters: dict) -> Geometry:
        """radius / eccentricity from a run's parameters (the bag's robbit record), else
        the defaults."""
        found = {}

        def visit(node):
            if isinstance(node, dict):
                for key, value in node.items():
                    if isinstance(value, dict):
                        visit(value)
                    elif key in ('radius', 'eccentricity') and key not in found:
                        found[key] = value

        visit(parameters or {})
        values = {
            k: float(v)
            for k, v in found.items()
            if isinstance(v, int | float) and not isinstance(v, bool)
        }
        try:
            return cls(**values)
        except ValueError:
            return cls()

    @property
    def flywheel_radius(self) -> float:
        return FLYWHEEL_RADIUS_FRACTION * self.radius


def disc_centre(geometry: Geometry, x, y, phi):
    """Disc centre (planar x, y [m]) for the CoM at (x, y) and body angle φ [rad]."""
    a = geometry.eccentricity
    return x - a * np.sin(phi), y + a * np.cos(phi)


def flywheel_spoke(geometry: Geometry, x, y, phi, flywheel_angle):
    """(centre, tip) of the flywheel spoke: the flywheel turns about the disc centre at
    φ + flywheel_angle (flywheel_angle relative to the body [rad]); the tip points straight
    down (like the CoM) at zero."""
    cx, cy = disc_centre(geometry, x, y, phi)
    angle = phi + flywheel_angle
    r = geometry.flywheel_radius
    return (cx, cy), (cx + r * np.sin(angle), cy - r * np.cos(angle))


def body_marker(geometry: Geometry, x, y, phi):
    """A rim point of the body, opposite the CoM (shows the body turning) [m]."""
    cx, cy = disc_centre(geometry, x, y, phi)
    r = geometry.radius
    return cx - r * np.sin(phi), cy + r * np.cos(phi)


def world_position(x, y):
    """3D world position (x, 0, y) of a planar point [m]."""
    return float(x), 0.0, float(y)


def world_quaternion(phi):
    """(x, y, z, w) of the body at planar angle φ [rad]: a rotation by −φ about world y."""
    return 0.0, -math.sin(0.5 * phi), 0.0, math.cos(0.5 * phi)


def quaternion_multiply(a, b):
    """Hamilton product a·b of (x, y, z, w) quaternions."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    )


# A Foxglove cylinder's axis is its local z; the disc's axis is the world y (normal to the
# plane of motion): turn the cylinder by 90° about x.
CYLINDER_TO_Y = (math.sin(math.pi / 4), 0.0, 0.0, math.cos(math.pi / 4))


def geometry_overrides(params_file) -> list[tuple[str, float]]:
    """[('radius', R), ('eccentricity', a)] of the sim_node section of a parameter file
    (ros2 --params-file YAML), for a view started next to that sim; [] when not found."""
    import yaml

    try:
        with open(params_file) as f:
            data = yaml.safe_load(f) or {}
    except (OSError, yaml.YAMLError):
        return []
    for node, section in data.items():
        if not (isinstance(section, dict) and str(node).rstrip('/').endswith('sim_node')):
            continue
        params = section.get('ros__parameters') or {}
        physics = params.get('physics') if isinstance(params.get('physics'), dict) else {}
        found = []
        for key in ('radius', 'eccentricity'):
            value = physics.get(key, params.get(f'physics.{key}'))
            if isinstance(value, int | float) and not isinstance(value, bool):
                found.append((key, float(value)))
        return found
    return []
