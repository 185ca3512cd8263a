"""Online gait metrics: GaitMetrics on ``gait/metrics`` every second of sim time.

``ros2 run robbit_analysis gait_metrics --ros-args -r __ns:=/robbit -p use_sim_time:=true``

Subscribes ``mocap/pose`` and ``sim/state`` (sensor-data QoS, best effort) and ``brake/events``
(reliable, transient local, so a late start still sees every brake). The figures come from the
same code as the offline analysis (metrics.OnlineGaitMetrics → compute_gait_figures) over the
last ``window`` seconds, with the window ending at the latest trajectory sample at or before
the publish time minus ``latency`` (0.1 s: a brake event and the sample of the same instant
travel on different topics); ``header.stamp`` is that window end. So a replayed bag gives
the offline figures of ``analyze`` for the same window end. Works on live and replayed topics.
"""

from __future__ import annotations

import math

from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, SetParametersResult
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.qos import (
    QoSDurabilityPolicy,
    QoSProfile,
    QoSReliabilityPolicy,
    qos_profile_sensor_data,
)

from robbit_analysis.metrics import CubeParams, OnlineGaitMetrics, planar_from_pose
from robbit_control import params as robbit_params
from robbit_control.params import STARTUP_ERRORS, RobbitNode, startup_failed
from robbit_msgs.msg import BrakeEvent, GaitMetrics, RobotState

SOURCES = ('auto', 'mocap', 'sim')


def _seconds(stamp) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


class GaitMetricsNode(RobbitNode):
    """Keeps a sliding window of trajectory and brakes; publishes the figures at 1 Hz."""

    def __init__(self) -> None:
        super().__init__('gait_metrics')
        self.add_on_set_parameters_callback(self._validate)
        window = self.declare_parameter(
            'window',
            10.0,
            ParameterDescriptor(
                description='sliding window of the figures [s]',
                floating_point_range=[FloatingPointRange(from_value=0.1, to_value=600.0)],
                read_only=True,
            ),
        ).value
        period = self.declare_parameter(
            'publish_period',
            1.0,
            ParameterDescriptor(
                description='publish period [s] (node clock: sim time with use_sim_time)',
                floating_point_range=[FloatingPointRange(from_value=0.01, to_value=60.0)],
                read_only=True,
            ),
        ).value
        self.latency = self.declare_parameter(
            'latency',
            0.1,
            ParameterDescriptor(
                description='the window ends this long before now [s]: samples and brake '
                'events of one instant come on different topics and may arrive apart',
                floating_point_range=[FloatingPointRange(from_value=0.0, to_value=10.0)],
                read_only=True,
            ),
        ).value
        self.source = self.declare_parameter(
            'source',
            'auto',
            ParameterDescriptor(
                description='trajectory: auto (mocap/pose once it arrives, else sim/state), '
                'mocap or sim',
                read_only=True,
            ),
        ).value
        cube = CubeParams()
        self.mocap = OnlineGaitMetrics(window, cube)
        self.sim = OnlineGaitMetrics(window, cube)
        self.publisher = self.create_publisher(GaitMetrics, 'gait/metrics', 10)
        self.create_subscription(PoseStamped, 'mocap/pose', self.on_pose, qos_profile_sensor_data)
        self.create_subscription(RobotState, 'sim/state', self.on_state, qos_profile_sensor_data)
        self.create_subscription(
            BrakeEvent,
            'brake/events',
            self.on_brake,
            QoSProfile(
                depth=100,
                reliability=QoSReliabilityPolicy.RELIABLE,
                durability=QoSDurabilityPolicy.TRANSIENT_LOCAL,
            ),
        )
        self.create_timer(period, self.publish_metrics)
        self.last = None
        self.get_logger().info(
            f'gait metrics over {window} s every {period} s, trajectory source {self.source}'
        )

    def _validate(self, params):
        for param in params:
            if param.name == 'source' and param.value not in SOURCES:
                return SetParametersResult(
                    successful=False, reason=f'source must be one of {SOURCES}'
                )
        return SetParametersResult(successful=True)

    def on_pose(self, msg: PoseStamped) -> None:
        p, q = msg.pose.position, msg.pose.orientation
        x, y, phi = planar_from_pose(p.x, p.z, q.y, q.w)
        self.mocap.add_sample(_seconds(msg.header.stamp), float(x), float(y), float(phi))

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


def main(args=None) -> None:
    try:
        robbit_params.init('gait_metrics', args)
    except STARTUP_ERRORS as error:
        startup_failed('gait_metrics', error)
    node = None
    try:
        try:
            node = GaitMetricsNode()
            node.check_overrides()
        except (*STARTUP_ERRORS, ValueError) as error:
            startup_failed('gait_metrics', error)
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
