"""mocap_node as its own process over DDS: the sim backend against sim/state, and CSV replay.

The sim backend runs beside a real sim_node; the test drives the motor through hw/motor/command
so the robot rolls (x and φ change) and compares every pose with the ground truth through the
frame map. The CSV test writes a small Motive export itself (motive_csv.write_motive_csv),
drives the replay's clock by publishing /clock, and checks that the file comes back.
"""

import bisect
import math
import time

from geometry_msgs.msg import PoseStamped
import numpy as np
import pytest
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from robbit_msgs.msg import HwMotorCommand, RobotState
from robbit_sim.mocap_frames import planar_to_pose, pose_to_planar
from robbit_sim.motive_csv import write_motive_csv

pytestmark = pytest.mark.ros

NS = ['--ros-args', '-r', '__ns:=/robbit']
RELIABLE = QoSProfile(depth=2000, reliability=ReliabilityPolicy.RELIABLE)
# best effort like every mocap consumer, deep enough that the test never drops for itself
SENSOR_DEEP = QoSProfile(depth=2000, reliability=ReliabilityPolicy.BEST_EFFORT)
POSITION_STD = 0.0005
ANGLE_STD = 0.002


def ns(stamp):
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def test_sim_pose_matches_ground_truth_through_the_frame_map(ros_processes, test_node):
    node = test_node.node
    states, poses = [], []
    state_sub = node.create_subscription(RobotState, 'sim/state', states.append, RELIABLE)
    pose_sub = node.create_subscription(PoseStamped, 'mocap/pose', poses.append, SENSOR_DEEP)
    motor = node.create_publisher(
        HwMotorCommand,
        'hw/motor/command',
        QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE),
    )
    ros_processes(
        'robbit_sim',
        'mocap_node',
        NS,
        params={
            'use_sim_time': True,
            'position_noise_std': POSITION_STD,
            'angle_noise_std': ANGLE_STD,
            'dropout_probability': 0.0,
            'single_frame_loss': 0.0,
            'seed': 11,
        },
    )
    test_node.wait_for_publishers(pose_sub)
    ros_processes(
        'robbit_sim', 'sim_node', NS, params={'pacing': 'realtime', 'realtime_factor': 1.0}
    )
    test_node.wait_for_subscribers(motor)
    test_node.wait_for_publishers(state_sub)
    motor.publish(HwMotorCommand(current_ma=1500))  # rolls forward: x grows, φ decreases
    test_node.spin_until(
        # poses inside the recorded ground truth (this test's sim/state subscription can
        # match seconds after mocap_node's when discovery is slow)
        # (counted against the truth received so far: on a slow host this test node's
        # reliable sim/state stream can lag its best-effort poses for a while)
        lambda: (
            states
            and sum(
                ns(states[0].header.stamp) < ns(p.header.stamp) <= ns(states[-1].header.stamp)
                for p in poses[-800:]
            )
            > 300
        ),
        timeout=60,
        what='300 poses',
    )
    stamps = [ns(s.header.stamp) for s in states]
    inside = [p for p in poses if stamps[0] < ns(p.header.stamp) <= stamps[-1]]
    assert len(inside) > 250
    dx, dy, dz, dphi = [], [], [], []
    for pose in inside:
        assert pose.header.frame_id == 'world'
        t = ns(pose.header.stamp)
        i = bisect.bisect_left(stamps, t)
        a, b = states[i - 1], states[i]
        w = (t - stamps[i - 1]) / (stamps[i] - stamps[i - 1])
        x, y, phi = (
            getattr(a, k) + w * (getattr(b, k) - getattr(a, k)) for k in ('x', 'y', 'phi')
        )
        p, q = pose.pose.position, pose.pose.orientation
        dx.append(p.x - x)
        dy.append(p.y)  # out of the plane: noise only
        dz.append(p.z - y)
        _, _, phi_measured = pose_to_planar((p.x, p.y, p.z), (q.x, q.y, q.z, q.w))
        dphi.append(math.remainder(phi_measured - phi, 2 * math.pi))
        # rotation by −φ about world y: the quaternion's y part is −sin(φ/2) (up to noise)
        _, q_truth = planar_to_pose(x, y, phi)
        assert abs(abs(np.dot(q_truth, (q.x, q.y, q.z, q.w))) - 1.0) < 50 * ANGLE_STD**2
    assert max(s.x for s in states) > 0.01 and min(s.phi for s in states) < -0.1
    for name, residual, std in (
        ('x', dx, POSITION_STD),
        ('y', dy, POSITION_STD),
        ('z', dz, POSITION_STD),
        ('phi', dphi, ANGLE_STD),
    ):
        residual = np.array(residual)
        assert np.abs(residual).max() < 5 * std, name
        assert 0.7 * std < residual.std() < 1.3 * std, name
        assert abs(residual.mean()) < 4 * std / math.sqrt(len(residual)), name
    # 250 Hz in sim time, exposures on the 4 ms grid
    pose_stamps = [ns(p.header.stamp) for p in poses]
    rate = (len(pose_stamps) - 1) / ((pose_stamps[-1] - pose_stamps[0]) * 1e-9)
    assert rate == pytest.approx(250.0, rel=0.05)
    assert all(abs(t - round(t / 4e6) * 4e6) <= 1e5 for t in pose_stamps)


def test_csv_replay_reproduces_the_file(ros_processes, test_node, tmp_path):
    frame_rate = 240.0
    n = 60
    times = np.arange(n) / frame_rate
    planar = [(0.01 * (i + 1), 0.1 + 0.001 * i, -0.05 * i) for i in range(n)]
    poses = [planar_to_pose(*p) for p in planar]
    positions = np.array([p for p, _ in poses])
    quaternions = np.array([q for _, q in poses])
    valid = np.ones(n, dtype=bool)
    valid[[10, 11, 12, 40]] = False  # occlusions: blank cells
    path = tmp_path / 'take.csv'
    write_motive_csv(
        path,
        times,
        {'other': (positions + 5.0, quaternions), 'robbit': (positions, quaternions, valid)},
        frame_rate=frame_rate,
        length_units='Millimeters',
    )

    node = test_node.node
    received = []
    pose_sub = node.create_subscription(PoseStamped, 'mocap/pose', received.append, SENSOR_DEEP)
    clock_pub = node.create_publisher(Clock, '/clock', QoSProfile(depth=10))
    mocap = ros_processes(
        'robbit_sim',
        'mocap_node',
        NS,
        params={
            'use_sim_time': True,
            'backend': 'csv',
            'csv_path': str(path),
            'rigid_body': 'robbit',
            'replay_rate': 0.5,
            'loop': True,
        },
    )
    test_node.wait_for_publishers(pose_sub)
    test_node.wait_for_subscribers(clock_pub)
    # The replay loops, and one whole loop is checked. The first one may be cut at its start:
    # the test's reader seeing the node's writer does not mean that writer has matched the
    # reader yet, and best-effort poses sent before then reach nobody (on a loaded host a fresh
    # clone's `make test` lost the first of 56 poses that way and waited for ever).
    expected = list(np.flatnonzero(valid))

    def one_loop():
        indices = [round(r.pose.position.x / 0.01) - 1 for r in received]
        starts = [k for k, i in enumerate(indices) if i == expected[0]]
        for k in starts:
            if len(indices) >= k + len(expected):
                return received[k : k + len(expected)]
        return None

    # drive the node's clock from 10 s in 1 ms steps until a whole loop is in. The replay starts
    # when the node first sees the clock, which on a loaded host can be a few hundred ms of
    # this clock late, so the clock runs on until then, for 20 s of wall time at most.
    t_ns = 10_000_000_000
    deadline = time.monotonic() + 20.0
    while one_loop() is None and time.monotonic() < deadline:
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(t_ns, 1_000_000_000)
        clock_pub.publish(msg)
        test_node.executor.spin_once(timeout_sec=0.002)
        t_ns += 1_000_000
    loop = one_loop()
    assert loop is not None, f'no whole replay loop in {len(received)} poses'
    assert mocap.alive()
    indices = [round(r.pose.position.x / 0.01) - 1 for r in loop]
    assert indices == expected  # every tracked frame once, in order
    first = ns(loop[0].header.stamp)
    for r, i in zip(loop, indices):
        assert r.header.frame_id == 'world'
        # original timing (scaled by replay_rate 0.5), on the node's (sim) clock
        assert ns(r.header.stamp) - first == pytest.approx(times[i] / 0.5 * 1e9, abs=1e3)
        p, q = r.pose.position, r.pose.orientation
        np.testing.assert_allclose((p.x, p.y, p.z), positions[i], atol=1e-8)
        assert abs(abs(np.dot((q.x, q.y, q.z, q.w), quaternions[i])) - 1.0) < 1e-9
