"""Frame map planar (x, y, φ) <-> mocap `world` pose, and Motive Y-up -> Z-up (ROS-free)."""

import math

import numpy as np
import pytest

from robbit_sim.mocap_frames import (
    planar_to_pose,
    pose_to_planar,
    poses_to_planar,
    quaternion_multiply,
    quaternion_to_matrix,
    small_rotation_quaternion,
    wrap_angle,
    y_up_to_z_up,
    z_up_to_y_up,
)


def test_position_maps_planar_height_to_world_z():
    position, _ = planar_to_pose(0.3, 0.1, 0.0)
    assert position == (0.3, 0.0, 0.1)


def test_positive_phi_turns_body_x_axis_upwards():
    # φ counter-clockwise in the paper's view (x right, y up): the body's x axis rises
    _, q = planar_to_pose(0.0, 0.1, math.pi / 2)
    r = quaternion_to_matrix(q)
    np.testing.assert_allclose(r[:, 0], [0.0, 0.0, 1.0], atol=1e-12)
    # and the rotation axis is −y (rotation by −φ about the world y axis)
    assert q[1] < 0.0 and q[0] == q[2] == 0.0


def test_rotation_by_minus_phi_about_world_y():
    phi = 0.7
    _, q = planar_to_pose(0.0, 0.0, phi)
    c, s = math.cos(-phi), math.sin(-phi)
    r_y = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    np.testing.assert_allclose(quaternion_to_matrix(q), r_y, atol=1e-12)


@pytest.mark.parametrize('phi', [-3.0, -1.2, -0.01, 0.0, 0.4, 2.9])
def test_round_trip(phi):
    position, q = planar_to_pose(1.5, 0.12, phi)
    x, y, phi_back = pose_to_planar(position, q)
    assert (x, y) == (1.5, 0.12)
    assert phi_back == pytest.approx(phi, abs=1e-12)


def test_poses_to_planar_inverts_the_design_map():
    phi = np.array([-2.5, -0.4, 0.0, 0.7, 3.0])
    zero = np.zeros(5)
    x, y, back = poses_to_planar(
        [1, 2, 3, 4, 5], [0.1] * 5, zero, np.sin(-phi / 2), zero, np.cos(-phi / 2)
    )
    assert back == pytest.approx(phi)
    assert list(x) == [1, 2, 3, 4, 5] and list(y) == [0.1] * 5


def test_small_tilt_out_of_plane_leaves_phi_unbiased():
    _, q = planar_to_pose(0.0, 0.0, 0.5)
    tilt = small_rotation_quaternion([0.002, 0.0, -0.003])  # about world x and z
    _, _, phi = pose_to_planar((0, 0, 0), quaternion_multiply(tilt, q))
    assert phi == pytest.approx(0.5, abs=1e-5)


def test_wrap_angle():
    assert wrap_angle(3 * math.pi) == pytest.approx(math.pi)
    assert wrap_angle(-math.pi) == pytest.approx(math.pi)
    assert wrap_angle(0.25 - 4 * math.pi) == pytest.approx(0.25)


def test_motive_y_up_axes_to_world_z_up():
    # Motive: y up, z = x × y points right (world −y)
    p, q = y_up_to_z_up([1.0, 2.0, 3.0], [0.0, 0.0, 0.0, 1.0])
    np.testing.assert_allclose(p, [1.0, -3.0, 2.0])
    np.testing.assert_allclose(q, [0.0, 0.0, 0.0, 1.0], atol=1e-12)  # identity stays identity


def test_motive_rotation_about_up_is_world_yaw():
    angle = 0.3
    q_motive = [0.0, math.sin(angle / 2), 0.0, math.cos(angle / 2)]  # about Motive's up (y)
    _, q = y_up_to_z_up([0, 0, 0], q_motive)
    np.testing.assert_allclose(q, [0.0, 0.0, math.sin(angle / 2), math.cos(angle / 2)], atol=1e-12)


def test_y_up_z_up_inverse():
    rng = np.random.default_rng(3)
    for _ in range(10):
        p = rng.normal(size=3)
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        p2, q2 = y_up_to_z_up(*z_up_to_y_up(p, q))
        np.testing.assert_allclose(p2, p, atol=1e-12)
        np.testing.assert_allclose(q2, q, atol=1e-12)
