"""Frame map between the paper's planar coordinates and the motion-capture world frame.

ROS-free. The robot moves in a vertical plane; the paper uses (x forward, y up, φ
counter-clockwise seen with x to the right and y up; docs/design.md §2). The mocap world frame is
REP 103 `world`: x forward, y left, z up (docs/design.md §4). The paper's plane is therefore the
world x-z plane, seen from −y (so that world x points right and z up), and

    position    = (x, 0, y)
    orientation = rotation by −φ about the world y axis

because a counter-clockwise turn in that view (x towards z) is a negative turn about +y:
R_y(−φ) maps x̂ to (cos φ, 0, sin φ).

Motive (OptiTrack) exports Y-up by default: x, y up, z = x × y. The change of axes to Z-up is
the +90° rotation about x, C = R_x(90°), (x, y, z)_motive -> (x, −z, y)_world. Orientations
are conjugated (C R C^T), so a rigid body that Motive reports at identity is at identity in
`world` as well (the mocap_optitrack convention).

Quaternions are (x, y, z, w) throughout, like geometry_msgs/Quaternion.
"""

from __future__ import annotations

import math

import numpy as np

# R_x(+90°): Motive Y-up axes -> world Z-up axes.
_Y_UP_TO_Z_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
_Q_Y_UP_TO_Z_UP = np.array([math.sin(math.pi / 4), 0.0, 0.0, math.cos(math.pi / 4)])


def planar_to_position(x: float, y: float) -> tuple[float, float, float]:
    """World position [m] of the CoM at planar (x forward [m], y up [m])."""
    return (float(x), 0.0, float(y))


def planar_to_quaternion(phi: float) -> tuple[float, float, float, float]:
    """World orientation (x, y, z, w) of the body at planar angle φ [rad]: R_y(−φ)."""
    half = -0.5 * float(phi)
    return (0.0, math.sin(half), 0.0, math.cos(half))


def planar_to_pose(x: float, y: float, phi: float):
    """(position, quaternion) in `world` for the planar pose (x [m], y [m], φ [rad])."""
    return planar_to_position(x, y), planar_to_quaternion(phi)


def quaternion_to_matrix(q) -> np.ndarray:
    """3x3 rotation matrix of the quaternion (x, y, z, w); normalised first."""
    qx, qy, qz, qw = np.asarray(q, dtype=float) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qz * qw), 2 * (qx * qz + qy * qw)],
            [2 * (qx * qy + qz * qw), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qx * qw)],
            [2 * (qx * qz - qy * qw), 2 * (qy * qz + qx * qw), 1 - 2 * (qx * qx + qy * qy)],
        ]
    )


def quaternion_multiply(a, b) -> np.ndarray:
    """Hamilton product a ⊗ b of (x, y, z, w) quaternions."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ]
    )


def quaternion_conjugate(q) -> np.ndarray:
    x, y, z, w = q
    return np.array([-x, -y, -z, w])


def small_rotation_quaternion(rotation_vector) -> np.ndarray:
    """Quaternion (x, y, z, w) of the rotation vector [rad] (axis times angle)."""
    v = np.asarray(rotation_vector, dtype=float)
    angle = float(np.linalg.norm(v))
    if angle < 1e-12:
        return np.array([0.5 * v[0], 0.5 * v[1], 0.5 * v[2], 1.0]) / math.sqrt(
            1.0 + 0.25 * angle * angle
        )
    axis = v / angle
    s = math.sin(0.5 * angle)
    return np.array([axis[0] * s, axis[1] * s, axis[2] * s, math.cos(0.5 * angle)])


def poses_to_planar(px, pz, qx, qy, qz, qw):
    """Planar (x [m], y [m], φ [rad]) arrays of world poses: position x, z and the orientation
    quaternion (x, y, z, w), arrays (or scalars) of one length; the inverse of `planar_to_pose`.

    φ is read from where the body's x axis points in the world x-z plane (the first column of
    the rotation matrix, R[2, 0] over R[0, 0], both scaled by |q|², so no normalisation), so a
    small out-of-plane tilt (mocap noise) does not bias it. φ is wrapped to [−π, π].
    """
    qx, qy, qz, qw = (np.asarray(q, dtype=float) for q in (qx, qy, qz, qw))
    phi = np.arctan2(2.0 * (qx * qz - qy * qw), qw * qw + qx * qx - qy * qy - qz * qz)
    return np.asarray(px, dtype=float), np.asarray(pz, dtype=float), phi


def pose_to_planar(position, quaternion) -> tuple[float, float, float]:
    """Planar (x [m], y [m], φ [rad]) of one world pose (`poses_to_planar`)."""
    x, y, phi = poses_to_planar(position[0], position[2], *quaternion)
    return float(x), float(y), float(phi)


def y_up_to_z_up(position, quaternion):
    """Motive Y-up (position [m], quaternion (x, y, z, w)) -> world Z-up, see module docstring."""
    p = _Y_UP_TO_Z_UP @ np.asarray(position, dtype=float)
    q = quaternion_multiply(
        quaternion_multiply(_Q_Y_UP_TO_Z_UP, quaternion), quaternion_conjugate(_Q_Y_UP_TO_Z_UP)
    )
    return p, q


def z_up_to_y_up(position, quaternion):
    """World Z-up -> Motive Y-up; the inverse of `y_up_to_z_up` (used to write test exports)."""
    p = _Y_UP_TO_Z_UP.T @ np.asarray(position, dtype=float)
    q = quaternion_multiply(
        quaternion_multiply(quaternion_conjugate(_Q_Y_UP_TO_Z_UP), quaternion), _Q_Y_UP_TO_Z_UP
    )
    return p, q


def wrap_angle(angle: float) -> float:
    """Angle wrapped to (−π, π] [rad]."""
    wrapped = math.remainder(float(angle), 2.0 * math.pi)
    return math.pi if wrapped == -math.pi else wrapped
