"""The impulse-actuated cube the paper compares the disc with (Section III-C, eqs 20-21).

The cube lies on a face; one angular impulse dzeta about the edge in contact throws it into a
ballistic hop (eq 20). Its size follows the disc: the centre of mass to edge distance is
l = 2 (R - a), with the take-off direction at alpha = pi/4 (docs/analysis.md). The robot's
mass and body inertia are reused.

Units: speeds m/s, impulses N*m*s, impulse per distance N*m*s/m, energies J.
The bag analysis (metrics.py) imports the cube line from here so that both use one formula.
"""

import math

import numpy as np

CUBE_TAKEOFF_ANGLE = math.pi / 4
CUBE_RESTITUTION_LINES = (0.0, 0.87)


def cube_lever(radius, eccentricity):
    """Centre-of-mass to edge distance l = 2 (R - a) [m] of the comparison cube."""
    return 2.0 * (radius - eccentricity)


def cube_impulse_per_distance(
    speed, *, lever, mass, inertia, gravity=9.81, restitution=0.0, angle=CUBE_TAKEOFF_ANGLE
):
    """Eq 21: impulse per travelled distance dzeta/x [N*m*s/m] of a hopping cube.

    speed: horizontal take-off speed u_x+ [m/s] (array or scalar); lever: l [m];
    mass [kg]; inertia: about the centre of mass [kg*m^2]; restitution: epsilon of the
    translational velocity kept at touchdown; angle: take-off direction alpha [rad].
    """
    speed = np.asarray(speed, dtype=float)
    pivot_inertia = mass * lever**2 + inertia
    with np.errstate(divide='ignore'):
        return (
            gravity * pivot_inertia * (1.0 - restitution) / (2.0 * lever * speed * math.sin(angle))
        )


def cube_speed(
    impulse_per_distance,
    *,
    lever,
    mass,
    inertia,
    gravity=9.81,
    restitution=0.0,
    angle=CUBE_TAKEOFF_ANGLE,
):
    """Eq 21 solved for the speed [m/s] at a given impulse per distance [N*m*s/m]."""
    ipd = np.asarray(impulse_per_distance, dtype=float)
    pivot_inertia = mass * lever**2 + inertia
    with np.errstate(divide='ignore'):
        return (
            gravity * pivot_inertia * (1.0 - restitution) / (2.0 * lever * ipd * math.sin(angle))
        )


def cube_takeoff_energy(*, lever, mass, gravity=9.81, angle=CUBE_TAKEOFF_ANGLE):
    """Smallest take-off energy [J] that rolls the cube onto its edge.

    Face down the centre of mass is l sin(alpha) above the ground; balanced on the edge it is
    l above it, so the impulse must supply m g l (1 - sin alpha) (the paper's ~0.8 J).
    """
    return mass * gravity * lever * (1.0 - math.sin(angle))


def cube_takeoff_impulse(*, lever, mass, inertia, gravity=9.81, angle=CUBE_TAKEOFF_ANGLE):
    """Single impulse [N*m*s] that gives the cube that energy as rotation about its edge.

    E = dzeta^2 / (2 (m l^2 + I_S)) (eq 20's angular part), the paper's ~0.3 N*m*s.
    """
    energy = cube_takeoff_energy(lever=lever, mass=mass, gravity=gravity, angle=angle)
    return math.sqrt(2.0 * energy * (mass * lever**2 + inertia))


def cube_line_for(params, speed, restitution=0.0):
    """Eq 21 for the cube that matches robot parameters `params` (RobotParams or MapParams).

    Reads radius, eccentricity, mass, body_inertia and gravity from `params`.
    """
    return cube_impulse_per_distance(
        speed,
        lever=cube_lever(params.radius, params.eccentricity),
        mass=params.mass,
        inertia=params.body_inertia,
        gravity=params.gravity,
        restitution=restitution,
    )
