"""Online gait metrics: GaitMetrics on ``gait/metrics`` every second of sim time.

``ros2 run robbit_analysis gait_metrics --ros-args -r __ns:=/robbit -p use_sim_time:=true``

Subscribes ``mocap/pose`` and ``sim/state`` (sensor-data QoS, best effort) and ``brake/events``
(reliable, transient local, so a late start still sees every brake). The figures come from the
same code as the offline analysis (metrics.OnlineGaitMetrics → compute_gait_figures) over the
last ``window`` seconds, with the window ending at the latest trajectory sample at or before
the publish time minus ``latency`` (0.1 s: a brake event and the sample of the same instant
travel on different topics); ``header.stamp`` is that window end. So a replayed bag gives
the offline figures of ``analyze`` for the same window end. Works on live and replayed topics.

CPU: the 1 kHz states and 250 Hz poses are not dispatched one callback each (that cost a
quarter to half a core); they wait in their subscriptions' history (``history_depth``, 1 s
of states) and are taken in batches every ``poll_period`` s of wall time (robbit_control
.polled), brakes with them (taken in the same poll, so a brake is never behind the samples
of its instant), and always just before the figures are computed, so everything that has
arrived is in. rclpy's C++ EventsExecutor ignores callback groups (it would dispatch the
polled subscriptions), so /clock, the publish timer and the parameter services run on a
Python executor, one non-blocking pass every ``SERVICE_PERIOD`` s.
"""

from __future__ import annotations

import math

from geometry_msgs.msg import PoseStamped
import numpy as np
from rclpy.qos import (
    QoSDurabilityPolicy,
    QoSHistoryPolicy,
    QoSProfile,
    QoSReliabilityPolicy,
)

from robbit_analysis.metrics import CubeParams, OnlineGaitMetrics
from robbit_common import params as robbit_params
from robbit_common.param_spec import ParamSpec
from robbit_common.params import RobbitNode
from robbit_common.polled import PolledGroup, never_dispatched, spin_polled, take_all
from robbit_common.published import CountedPublishers
from robbit_common.qos import contract_qos
from robbit_msgs.msg import BrakeEvent, GaitMetrics, RobotState
from robbit_sim.mocap_frames import poses_to_planar

SOURCES = ('auto', 'mocap', 'sim')
SERVICE_PERIOD = 0.05  # [s] wall time between executor passes (brakes, clock, timer, services)


def _seconds(stamp) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


GAIT_METRICS_PARAMETERS = (
    ParamSpec('window', 10.0, '', 'sliding window of the figures [s]', 0.1, 600.0, True),
    ParamSpec(
        'publish_period',
        1.0,
        '',
        'publish period [s] (node clock: sim time with use_sim_time)',
        0.01,
        60.0,
        True,
    ),
    ParamSpec(
        'latency',
        0.1,
        '',
        'the window ends this long before now [s]: samples and brake '
        'events of one instant come on different topics and may arrive apart',
        0.0,
        10.0,
        True,
    ),
    ParamSpec(
        'source',
        'auto',
        '',
        'trajectory: auto (mocap/pose once it arrives, else sim/state), mocap or sim',
        read_only=True,
    ),
    ParamSpec(
        'poll_period',
        0.05,
        '',
        'sim/state and mocap/pose are taken in batches this often [s] (wall time)',
        0.001,
        0.5,
        True,
    ),
    ParamSpec(
        'history_depth',
        1000,
        '',
        'subscription history of sim/state and mocap/pose [messages]: '
        'holds what arrives between two takes (1000: 1 s of 1 kHz states)',
        read_only=True,
    ),
)


class GaitMetricsNode(CountedPublishers, RobbitNode):
    """Keeps a sliding window of trajectory and brakes; publishes the figures at 1 Hz."""

    def __init__(self) -> None:
        super().__init__('gait_metrics')
        self.add_on_set_parameters_callback(self._validate)
        values = robbit_params.declare_all(self, GAIT_METRICS_PARAMETERS)
        window = values['window']
        period = values['publish_period']
        self.latency = values['latency']
        self.source = values['source']
        self.poll_period = values['poll_period']
        depth = values['history_depth']
        cube = CubeParams()
        self.mocap = OnlineGaitMetrics(window, cube)
        self.sim = OnlineGaitMetrics(window, cube)
        self.publisher = self.create_publisher(GaitMetrics, 'gait/metrics', 10)
        # sensor-data QoS (best effort, volatile) with a history deep enough for the polls
        sensor = QoSProfile(
            depth=max(1, int(depth)),
            history=QoSHistoryPolicy.KEEP_LAST,
            reliability=QoSReliabilityPolicy.BEST_EFFORT,
            durability=QoSDurabilityPolicy.VOLATILE,
        )
        polled = PolledGroup()
        self.pose_sub = self.create_subscription(
            PoseStamped, 'mocap/pose', never_dispatched, sensor, callback_group=polled
        )
        self.state_sub = self.create_subscription(
            RobotState, 'sim/state', never_dispatched, sensor, callback_group=polled
        )
        self.brake_sub = self.create_subscription(
            BrakeEvent,
            'brake/events',
            never_dispatched,
            contract_qos('brake/events', 100),
            callback_group=polled,
        )
        self.create_timer(period, self.publish_metrics)
        self.start_diagnostics()  # its counters on /diagnostics (robbit_common.diagnostics)
        self.last = None
        self.get_logger().info(
            f'gait metrics over {window} s every {period} s, trajectory source {self.source}'
        )

    def _validate(self, params):
        return robbit_params.check_choices(params, {'source': SOURCES})

    def poll(self) -> None:
        """Take every queued brake, sim/state and mocap/pose (oldest first) into the windows."""
        for msg in take_all(self.brake_sub):
            self.on_brake(msg)
            self.count_received(self.brake_sub.topic_name)
        poses = list(take_all(self.pose_sub))
        if poses:
            self.on_poses(poses)
            self.count_received(self.pose_sub.topic_name, len(poses))
        sim, taken = self.sim, 0
        for msg in take_all(self.state_sub):
            t = _seconds(msg.header.stamp)
            sim.add_sample(t, msg.x, msg.y, msg.phi)
            sim.add_contact(t, msg.in_contact)
            taken += 1
        self.count_received(self.state_sub.topic_name, taken)

    def on_poses(self, poses: list) -> None:
        """A batch of PoseStamped into the mocap window (planar map once for the batch)."""
        p = np.array(
            [
                (
                    m.pose.position.x,
                    m.pose.position.z,
                    m.pose.orientation.x,
                    m.pose.orientation.y,
                    m.pose.orientation.z,
                    m.pose.orientation.w,
                )
                for m in poses
            ],
            dtype=float,
        ).reshape(-1, 6)
        xs, ys, phis = poses_to_planar(*p.T)
        for msg, x, y, phi in zip(poses, xs.tolist(), ys.tolist(), phis.tolist()):
            self.mocap.add_sample(_seconds(msg.header.stamp), x, y, phi)

    def on_pose(self, msg: PoseStamped) -> None:
        self.on_poses([msg])

    def on_state(self, msg: RobotState) -> None:
        t = _seconds(msg.header.stamp)
        self.sim.add_sample(t, msg.x, msg.y, msg.phi)
        self.sim.add_contact(t, msg.in_contact)

    def on_brake(self, msg: BrakeEvent) -> None:
        t = _seconds(msg.header.stamp)
        for metrics in (self.mocap, self.sim):
            metrics.add_brake(t, msg.impulse, msg.hop)

    def current(self):
        """(metrics, source name) per the source parameter."""
        starts = [m.run_start for m in (self.mocap, self.sim) if m.run_start is not None]
        for metrics in (self.mocap, self.sim):  # the run starts with the first sample of any
            metrics.run_start = min(starts) if starts else None
        if self.source == 'mocap' or (self.source == 'auto' and self.mocap.samples):
            # mocap has no contact flag: borrow the ground truth's when it is there.
            self.mocap.contacts = self.sim.contacts
            return self.mocap, 'mocap'
        return self.sim, 'sim'

    def publish_metrics(self) -> None:
        self.poll()  # every sample that has arrived, whatever the poll phase
        metrics, source = self.current()
        now = self.get_clock().now().nanoseconds * 1e-9
        figures = metrics.figures(t_end=now - self.latency, source=source)
        if not math.isfinite(figures.window_end):
            return  # nothing received yet
        msg = GaitMetrics()
        end_ns = round(figures.window_end * 1e9)
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(end_ns, 1_000_000_000)
        msg.header.frame_id = source
        msg.speed = figures.speed  # NaN while undefined (no distance yet, no brakes)
        msg.impulse_per_distance = figures.impulse_per_distance
        msg.hop_frequency = figures.hop_frequency
        msg.hops = figures.hops
        msg.window = figures.window
        self.publisher.publish(msg)
        self.last = figures


def _spin(node, stopped) -> None:
    spin_polled(node, node.poll_period, node.poll, stopped, SERVICE_PERIOD)


def main(args=None) -> None:
    # what it received is logged as it goes (CountedPublishers) and in its /diagnostics report
    robbit_params.run_node('gait_metrics', GaitMetricsNode, _spin, args)


if __name__ == '__main__':
    main()
