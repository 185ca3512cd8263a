"""`ros2 run robbit_sim mocap_node`: the motion-capture pose source (docs/design.md §4).

Publishes geometry_msgs/PoseStamped on mocap/pose (sensor-data QoS), frame `world` (x forward,
y left, z up), stamped at the exposure time of each camera frame. The planar pose maps to
position (x, 0, y) and the rotation by −φ about the world y axis (mocap_frames).

Backends (parameter `backend`):

- sim: samples the ground truth sim/state at `rate` (250 Hz) exposure instants k/rate (plus a
  uniform jitter), interpolating linearly between the 1 kHz states; adds white Gaussian
  position noise per axis and a small random rotation; drops frames in occlusion bursts
  (Gilbert-Elliott: a burst starts with `dropout_probability` per frame and lasts
  `dropout_mean_length` frames on average) and isolated frames with `single_frame_loss`; and
  publishes each frame `latency` after its exposure. Time comes from the sim/state stamps
  only, and the random generator is seeded, so two runs of the same sim give the same poses.
  The 1 kHz states are taken in batches every `poll_period` s of wall time (robbit_common
  .polled: a fraction of the CPU of one callback per state), so a pose goes out up to that
  much later than its publication time; its stamp (the exposure) does not move.
  Defaults follow docs/sim.md (motion capture).
- csv: replays a Motive CSV export (motive_csv) with its original timing on the node's clock
  (sim time when use_sim_time is true), scaled by `replay_rate`: frame i is published at
  t0 + (t_i − t_first)/replay_rate and stamped with that time, t0 being the first instant the
  clock is valid. Occluded frames (blank cells) are not published, as a live driver would not.

`SimulatedMocap` (robbit_sim.mocap) is the ROS-free sim backend (tested without ROS).
"""

from __future__ import annotations

import math

from geometry_msgs.msg import PoseStamped
import numpy as np
from rcl_interfaces.msg import SetParametersResult
import rclpy

try:
    from rclpy.experimental import EventsExecutor
except ImportError:  # older rclpy
    EventsExecutor = None
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data

from robbit_common import params as robbit_params
from robbit_common.params import RobbitNode, declare_all
from robbit_common.polled import PolledGroup, never_dispatched, spin_polled, take_all
from robbit_common.published import CountedPublishers
from robbit_msgs.msg import RobotState

from .mocap import NS_PER_S, MocapFrame, SimulatedMocap
from .motive_csv import read_motive_csv
from .sim_params import MOCAP_SPECS

MOCAP_CHOICES = {spec.name: spec.choices for spec in MOCAP_SPECS if spec.choices}
_SERVICE_POLL = 0.05  # [s] wall time between executor passes when sim/state is polled


def _to_msg(frame: MocapFrame, frame_id: str) -> PoseStamped:
    msg = PoseStamped()
    msg.header.frame_id = frame_id
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(frame.stamp_ns, NS_PER_S)
    p, q = msg.pose.position, msg.pose.orientation
    p.x, p.y, p.z = frame.position
    q.x, q.y, q.z, q.w = frame.orientation
    return msg


class MocapNode(CountedPublishers, RobbitNode):
    def __init__(self) -> None:
        super().__init__('mocap_node')
        self._names = {s.name for s in MOCAP_SPECS}
        self.add_on_set_parameters_callback(self._validate)
        v = declare_all(self, MOCAP_SPECS)
        self.frame_id = v['frame_id']
        self.add_post_set_parameters_callback(self._apply)
        self.pose_pub = self.create_publisher(PoseStamped, 'mocap/pose', qos_profile_sensor_data)
        self.published = 0
        report = self.start_diagnostics()  # its counters on /diagnostics
        report.add_values(lambda: {'poses': self.published})
        if v['backend'] == 'sim':
            self.model = SimulatedMocap(
                v['rate'],
                v['latency'],
                v['frame_jitter'],
                v['position_noise_std'],
                v['angle_noise_std'],
                v['dropout_probability'],
                v['dropout_mean_length'],
                v['single_frame_loss'],
                v['seed'],
                v['stamp'],
            )
            self.poll_period = v['poll_period']
            polled = self.poll_period > 0.0
            # a polled history holds 1 s of 1 kHz states (the host may starve us that long)
            self.state_sub = self.create_subscription(
                RobotState,
                'sim/state',
                never_dispatched if polled else self._on_state,
                QoSProfile(depth=1000 if polled else 100, reliability=ReliabilityPolicy.RELIABLE),
                callback_group=PolledGroup() if polled else None,
            )
            self.get_logger().info(
                f'mocap_node: backend sim, {v["rate"]:g} Hz, latency {v["latency"] * 1e3:g} ms, '
                f'noise {v["position_noise_std"] * 1e3:g} mm / '
                f'{math.degrees(v["angle_noise_std"]):g} deg, bursts '
                f'p={v["dropout_probability"]:g} mean {v["dropout_mean_length"]:g} frames, '
                f'seed {v["seed"]}'
            )
        else:
            if not v['csv_path']:
                raise ValueError('backend csv needs csv_path')
            take = read_motive_csv(v['csv_path'], v['length_units'])
            track = take.world_track(v['rigid_body'], v['up_axis'][0])
            self.replay_rate = v['replay_rate']
            self.loop = v['loop']
            self.track = track
            self.valid_indices = np.flatnonzero(track.valid)
            if len(self.valid_indices) == 0:
                raise ValueError(f'{v["csv_path"]}: rigid body {track.name!r} has no valid frame')
            self.t_first = float(track.times[0])
            span = float(track.times[-1] - track.times[0])
            frame = 1.0 / take.frame_rate if take.frame_rate > 0 else 0.0
            self.loop_span_ns = round((span + frame) / self.replay_rate * NS_PER_S)
            self._cursor = 0
            self._t0_ns = None
            self._finished = False
            # finer than the frame period, so each frame goes out within 1 ms of its time
            self.create_timer(0.001, self._on_replay_tick)
            self.get_logger().info(
                f'mocap_node: backend csv, {v["csv_path"]}: rigid body {track.name!r}, '
                f'{len(track.times)} frames ({len(self.valid_indices)} tracked) at '
                f'{take.frame_rate:g} Hz, {take.info.get("Length Units", "?")}, up axis '
                f'{v["up_axis"]}, replay rate {self.replay_rate:g}'
            )

    def _validate(self, parameters):
        result = robbit_params.check_choices(parameters, MOCAP_CHOICES)
        if not result.successful:
            return result
        for p in parameters:
            if p.name == 'frame_id' and not p.value:
                return SetParametersResult(successful=False, reason='frame_id must not be empty')
        return SetParametersResult(successful=True)

    def _apply(self, parameters):
        for p in parameters:
            if p.name == 'frame_id':
                self.frame_id = p.value

    # -- sim backend ------------------------------------------------------------------------

    def poll(self) -> None:
        """Take the states queued since the last poll (backend sim, poll_period > 0)."""
        taken = 0
        for msg in take_all(self.state_sub):
            self._on_state(msg)
            taken += 1
        if taken:
            self.count_received(self.state_sub.topic_name, taken)

    def _on_state(self, msg: RobotState) -> None:
        stamp = msg.header.stamp.sec * NS_PER_S + msg.header.stamp.nanosec
        for frame in self.model.add_state(stamp, msg.x, msg.y, msg.phi):
            self.pose_pub.publish(_to_msg(frame, self.frame_id))
            self.published += 1

    # -- csv backend ------------------------------------------------------------------------

    def _on_replay_tick(self) -> None:
        now = self.get_clock().now().nanoseconds
        if now == 0:
            return  # sim time not received yet
        if self._t0_ns is None:
            self._t0_ns = now
        track = self.track
        while not self._finished:
            if self._cursor >= len(track.times):
                if not self.loop:
                    self._finished = True
                    self.get_logger().info(
                        f'csv replay finished: {self.published} poses published'
                    )
                    return
                self._cursor = 0
                self._t0_ns += self.loop_span_ns
            i = self._cursor
            due = self._t0_ns + round(
                (track.times[i] - self.t_first) / self.replay_rate * NS_PER_S
            )
            if due > now:
                return
            self._cursor += 1
            if track.valid[i]:
                frame = MocapFrame(due, tuple(track.positions[i]), tuple(track.quaternions[i]))
                self.pose_pub.publish(_to_msg(frame, self.frame_id))
                self.published += 1


def _spin(node, stopped) -> None:
    if getattr(node, 'poll_period', 0.0) > 0.0:
        # sim/state taken in batches every poll_period; services every _SERVICE_POLL s
        spin_polled(node, node.poll_period, node.poll, stopped, _SERVICE_POLL)
        return
    # One callback per state (or the csv replay timer): the C++ events executor; a Python
    # wait set rebuilt for each of 1000 callbacks a second falls behind.
    executor = EventsExecutor() if EventsExecutor is not None else SingleThreadedExecutor()
    executor.add_node(node)
    # bounded waits: our SIGINT/SIGTERM handler only runs between them
    while rclpy.ok() and not stopped():
        executor.spin_once(timeout_sec=0.1)


def _log_published(node) -> None:
    dropped = getattr(getattr(node, 'model', None), 'dropped', 0)
    node.get_logger().info(f'{node.published} poses published, {dropped} frames dropped')


def main(args=None) -> None:
    robbit_params.run_node(
        'mocap_node', MocapNode, _spin, args, code=2, errors=(OSError,), on_exit=_log_published
    )


if __name__ == '__main__':
    main()
