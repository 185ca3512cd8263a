"""``ros2 run robbit_analysis view``: the robot live in Foxglove (WebSocket, Foxglove SDK).

``robbit-stack --view`` and ``robbit-replay BAG --view`` start it; by hand:
``ros2 run robbit_analysis view --ros-args -r __ns:=/robbit -p port:=8765``, then open
``ws://127.0.0.1:8765`` in Foxglove (docs/view.md; layout docs/foxglove/robbit_layout.json).

What a viewer gets (log times and the server time are the run's sim time):

- ``/robbit/view/scene`` (foxglove.SceneUpdate) at ``rate`` Hz of wall time: ground, the disc
  in the world frame with its CoM marked, the flywheel with a spoke at its angle relative to
  the body, the disc red while the brake is engaged (brake/command), the CoM trail of the
  last ``trail`` seconds, the mocap pose as a second, translucent disc; ``/robbit/view/tf``
  (foxglove.FrameTransform world → robbit_body, at the disc centre);
- JSON plot channels named like the recorded ROS topics, so one layout plots a bag and the
  live view alike: ``/robbit/sim/state`` (x, y, phi, flywheel_velocity = ω_rel, ...),
  ``/robbit/motor/state`` (torque_setpoint, torque_applied), ``/robbit/brake/events`` (dζ per
  hop: impulse) and ``/robbit/gait/metrics`` (speed, impulse_per_distance);
- every node's report: ``/diagnostics`` (the DiagnosticArray layout in JSON, for Foxglove's
  Diagnostics panels) and ``/robbit/view/health`` (per stream sent / received by each node,
  trips, recorder losses, the sim's real-time factor, publish rates: diagnostics_view);
- parameters ``/robbit/brake_trigger.torque`` and ``/robbit/brake_trigger.impulse_limit``:
  setting one in the viewer sets it on brake_trigger through its ROS parameter service (the
  answer, accepted or the reason it was refused, comes back as the parameter value and a
  status message).

Cost on the realtime graph (docs/design.md §3): one process. The high-rate streams (sim/state,
motor/state, mocap/pose) are not delivered to callbacks: they are subscriptions with a
history of one sample, best effort, on a node no executor spins, and the frame loop takes the
latest sample of each when it draws a frame (DDS drops the rest), so their cost does not grow
with the publish rate (any rate ≥ the frame rate works). brake/events, gait/metrics and the
parameter service client run on rclpy's EventsExecutor in a second thread. Frames are paced
on the wall clock; a frame that would be late is skipped, never queued; the SDK keeps at
most ``backlog`` messages per client and drops the oldest for a slow client, and nothing is
drawn while no client subscribes. Nothing here waits on the graph.
"""

from __future__ import annotations

from collections import deque
import json
import math
import sys
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import (
    ParameterEvent,
)
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.parameter import Parameter as RosParameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import (
    QoSHistoryPolicy,
    QoSProfile,
    QoSReliabilityPolicy,
)

from robbit_analysis import scene
from robbit_analysis.diagnostics_view import diagnostic_array, graph_health
from robbit_common import params as robbit_params
from robbit_common.diagnostics import TOPIC as DIAGNOSTICS
from robbit_common.diagnostics import parse_array
from robbit_common.param_spec import ParamSpec
from robbit_common.qos import contract_qos
from robbit_msgs.msg import BrakeCommand, BrakeEvent, GaitMetrics, MotorState, RobotState
from robbit_sim.mocap_frames import pose_to_planar

DEFAULT_PORT = 8765
PARAM_RETRY = 2.0  # [s] wall time before an unanswered parameter request is sent again
CONTROLLER = 'brake_trigger'
TUNABLE = ('torque', 'impulse_limit')  # brake_trigger parameters offered to the viewer
SET_TIMEOUT = 2.0  # [s] wall, for brake_trigger's answer to a parameter set
WORLD = 'world'
BODY_FRAME = 'robbit_body'

# Colours (r, g, b, a).
BODY = (0.30, 0.45, 0.70, 1.0)
BODY_BRAKED = (0.85, 0.20, 0.15, 1.0)
FLYWHEEL = (0.85, 0.85, 0.80, 1.0)
SPOKE = (0.10, 0.10, 0.10, 1.0)
COM = (0.05, 0.05, 0.05, 1.0)
TRAIL = (0.95, 0.60, 0.10, 1.0)
MOCAP = (0.20, 0.80, 0.30, 0.30)
GROUND = (0.55, 0.50, 0.45, 1.0)
TICKS = (0.25, 0.22, 0.20, 1.0)


def stamp_ns(stamp) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def parameter_name(namespace: str, name: str) -> str:
    """The viewer-side name of a brake_trigger parameter, foxglove_bridge style."""
    return f'{namespace.rstrip("/")}/{CONTROLLER}.{name}'


class LatestSample:
    """The newest message of a topic, taken when asked (no callback per message).

    KEEP_LAST 1, best effort: the DDS reader keeps the newest sample and drops older ones;
    the subscription lives on a node no executor spins, so nothing runs per message here.
    """

    QOS = QoSProfile(
        history=QoSHistoryPolicy.KEEP_LAST,
        depth=1,
        reliability=QoSReliabilityPolicy.BEST_EFFORT,
    )

    def __init__(self, node, msg_type, topic, qos=None):
        self.subscription = node.create_subscription(
            msg_type, topic, _never_called, qos or self.QOS
        )
        self.last = None
        self.taken = 0

    def take(self):
        """The newest message since the last call (None when nothing new)."""
        newest = None
        sub = self.subscription
        with sub.handle:
            while True:
                taken = sub.handle.take_message(sub.msg_type, sub.raw)
                if taken is None:
                    break
                newest = taken[0]
        if newest is not None:
            self.last = newest
            self.taken += 1
        return newest


def _never_called(_msg):  # pragma: no cover - the sampler node is never spun
    raise AssertionError('LatestSample subscriptions are polled, not spun')


def _color(rgba):
    from foxglove.messages import Color

    return Color(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])


def _pose(position, orientation=(0.0, 0.0, 0.0, 1.0)):
    from foxglove.messages import Pose, Quaternion, Vector3

    return Pose(
        position=Vector3(x=position[0], y=position[1], z=position[2]),
        orientation=Quaternion(
            x=orientation[0], y=orientation[1], z=orientation[2], w=orientation[3]
        ),
    )


def _timestamp(t_ns: int):
    from foxglove.messages import Timestamp

    sec, nsec = divmod(int(t_ns), 1_000_000_000)
    return Timestamp(sec, nsec)


def _point(x, y, z):
    from foxglove.messages import Point3

    return Point3(x=float(x), y=float(y), z=float(z))


def build_scene(
    geometry: scene.Geometry, state, t_ns: int, trail=(), mocap=None, braked: bool = False
):
    """foxglove.SceneUpdate of one frame.

    state: anything with x, y, phi, flywheel_angle, brake_locked (RobotState); trail: CoM
    points (x, y) [m]; mocap: (x, y, φ) of the mocap pose or None; braked: the brake is
    engaged (the disc is drawn red, as it is while state.brake_locked). Frame `world`, z up.
    """
    from foxglove.messages import (
        CubePrimitive,
        CylinderPrimitive,
        LinePrimitive,
        LinePrimitiveLineType,
        SceneEntity,
        SceneUpdate,
        SpherePrimitive,
        Vector3,
    )

    ts = _timestamp(t_ns)
    R = geometry.radius
    x, y, phi = float(state.x), float(state.y), float(state.phi)
    cx, cy = scene.disc_centre(geometry, x, y, phi)
    body_q = scene.world_quaternion(phi)
    disc_q = scene.quaternion_multiply(body_q, scene.CYLINDER_TO_Y)
    thickness = 0.25 * R
    front = -0.5 * thickness - 0.005  # the viewer looks along +y: markers on the -y face

    ground_x = math.floor(cx)  # the ground moves in whole metres: the ticks stay put
    ticks = []
    for k in range(-30, 31):
        tx = ground_x + 0.1 * k
        tx = round(tx, 6)
        ticks += [_point(tx, front, 0.0), _point(tx, front, -0.03 if k % 10 else -0.06)]
    ground = SceneEntity(
        timestamp=ts,
        frame_id=WORLD,
        id='ground',
        cubes=[
            CubePrimitive(
                pose=_pose((ground_x, 0.0, -0.01)),
                size=Vector3(x=6.0, y=4.0 * R, z=0.02),
                color=_color(GROUND),
            )
        ],
        lines=[
            LinePrimitive(
                type=LinePrimitiveLineType.LineList,
                thickness=2.0,
                scale_invariant=True,
                points=ticks,
                color=_color(TICKS),
            )
        ],
    )

    (fx, fy), (tx, ty) = scene.flywheel_spoke(geometry, x, y, phi, float(state.flywheel_angle))
    mx, my = scene.body_marker(geometry, x, y, phi)
    braked = braked or bool(state.brake_locked)
    body = SceneEntity(
        timestamp=ts,
        frame_id=WORLD,
        id='body',
        cylinders=[
            CylinderPrimitive(
                pose=_pose(scene.world_position(cx, cy), disc_q),
                size=Vector3(x=2 * R, y=2 * R, z=thickness),
                bottom_scale=1.0,
                top_scale=1.0,
                color=_color(BODY_BRAKED if braked else BODY),
            ),
            CylinderPrimitive(  # the flywheel, just in front of the body's face
                pose=_pose((cx, front - 0.005, cy), disc_q),
                size=Vector3(
                    x=2 * geometry.flywheel_radius, y=2 * geometry.flywheel_radius, z=0.01
                ),
                bottom_scale=1.0,
                top_scale=1.0,
                color=_color(FLYWHEEL),
            ),
        ],
        spheres=[
            SpherePrimitive(  # the off-centred mass (CoM)
                pose=_pose((x, front - 0.02, y)),
                size=Vector3(x=0.3 * R, y=0.3 * R, z=0.3 * R),
                color=_color(COM),
            )
        ],
        lines=[
            LinePrimitive(  # flywheel spoke: its angle relative to the body
                type=LinePrimitiveLineType.LineList,
                thickness=0.02 * R * 5,
                points=[_point(fx, front - 0.012, fy), _point(tx, front - 0.012, ty)],
                color=_color(SPOKE),
            ),
            LinePrimitive(  # body spoke: centre to the rim opposite the CoM
                type=LinePrimitiveLineType.LineList,
                thickness=0.05 * R,
                points=[_point(cx, front, cy), _point(mx, front, my)],
                color=_color((1.0, 1.0, 1.0, 1.0)),
            ),
        ],
    )
    entities = [ground, body]
    if len(trail) >= 2:
        entities.append(
            SceneEntity(
                timestamp=ts,
                frame_id=WORLD,
                id='trail',
                lines=[
                    LinePrimitive(
                        type=LinePrimitiveLineType.LineStrip,
                        thickness=3.0,
                        scale_invariant=True,
                        points=[_point(px, front - 0.03, py) for px, py in trail],
                        color=_color(TRAIL),
                    )
                ],
            )
        )
    if mocap is not None:
        mx_, my_, mphi = mocap
        mcx, mcy = scene.disc_centre(geometry, mx_, my_, mphi)
        mq = scene.quaternion_multiply(scene.world_quaternion(mphi), scene.CYLINDER_TO_Y)
        entities.append(
            SceneEntity(
                timestamp=ts,
                frame_id=WORLD,
                id='mocap',
                cylinders=[
                    CylinderPrimitive(
                        pose=_pose((mcx, 0.5 * thickness + 0.01, mcy), mq),
                        size=Vector3(x=2.04 * R, y=2.04 * R, z=thickness),
                        bottom_scale=1.0,
                        top_scale=1.0,
                        color=_color(MOCAP),
                    )
                ],
                spheres=[
                    SpherePrimitive(
                        pose=_pose((mx_, 0.5 * thickness + 0.02, my_)),
                        size=Vector3(x=0.2 * R, y=0.2 * R, z=0.2 * R),
                        color=_color(MOCAP),
                    )
                ],
            )
        )
    return SceneUpdate(entities=entities)


def json_schema(fields: dict[str, str]) -> dict:
    return {'type': 'object', 'properties': {k: {'type': v} for k, v in fields.items()}}


STATE_FIELDS = {
    'x': 'number',
    'y': 'number',
    'phi': 'number',
    'x_dot': 'number',
    'flywheel_angle': 'number',
    'flywheel_velocity': 'number',
    'brake_locked': 'boolean',
    'in_contact': 'boolean',
}
MOTOR_FIELDS = {'torque_setpoint': 'number', 'torque_applied': 'number', 'current': 'number'}
BRAKE_FIELDS = {
    'hop': 'integer',
    'impulse': 'number',
    'relative_speed': 'number',
    'torque': 'number',
    'stance_time': 'number',
}
METRICS_FIELDS = {
    'speed': 'number',
    'impulse_per_distance': 'number',
    'hop_frequency': 'number',
    'hops': 'integer',
    'window': 'number',
}


def as_dict(msg, fields) -> dict:
    """The fields of a ROS message as JSON values (NaN/inf as null), with header.stamp."""
    out = {}
    for name, kind in fields.items():
        value = getattr(msg, name)
        if kind == 'number':
            value = float(value)
            value = value if math.isfinite(value) else None
        elif kind == 'integer':
            value = int(value)
        else:
            value = bool(value)
        out[name] = value
    out['header'] = {
        'stamp': {'sec': int(msg.header.stamp.sec), 'nanosec': int(msg.header.stamp.nanosec)}
    }
    return out


VIEW_PARAMETERS = (
    # 40, not 30: a frame that would be late is skipped, so a 30 Hz cadence delivered
    # 28.9-30.2 frames/s on a busy host; the issue asks >= 30
    ParamSpec('rate', 40.0, '', 'frames per second of wall time [Hz]', 1.0, 120.0, True),
    ParamSpec(
        'port', DEFAULT_PORT, '', 'WebSocket port (0: any free port, logged)', 0, 65535, True
    ),
    ParamSpec('host', '127.0.0.1', '', 'address to listen on', read_only=True),
    ParamSpec('trail', 3.0, '', 'CoM trail length [s] of sim time', 0.0, 60.0, True),
    ParamSpec(
        'backlog',
        64,
        '',
        'messages buffered per client before the oldest is dropped',
        8,
        100000,
        True,
    ),
)


class ViewNode:
    """The view process: ROS side (samplers + EventsExecutor) and the Foxglove server."""

    def __init__(self, context, args=None):
        self.context = context
        self.node = rclpy.create_node('view', context=context, cli_args=args)
        n = self.node
        # Its own name and no global remaps (a `__node:=` remap would rename it too).
        self.sampler = rclpy.create_node(
            f'{n.get_name()}_sampler',
            namespace=n.get_namespace(),
            context=context,
            use_global_arguments=False,
            enable_rosout=False,
            start_parameter_services=False,
        )
        values = robbit_params.declare_all(n, VIEW_PARAMETERS)
        self.rate = values['rate']
        self.port = values['port']
        self.host = values['host']
        self.trail_seconds = values['trail']
        self.backlog = values['backlog']
        radius = n.declare_parameter('radius', scene.DEFAULT_RADIUS).value
        eccentricity = n.declare_parameter('eccentricity', scene.DEFAULT_ECCENTRICITY).value
        try:
            self.geometry = scene.Geometry(float(radius), float(eccentricity))
        except ValueError as error:
            n.get_logger().warning(f'{error}; drawing the default disc')
            self.geometry = scene.Geometry()
        self.namespace = n.get_namespace()

        self.state = LatestSample(self.sampler, RobotState, 'sim/state')
        self.motor = LatestSample(self.sampler, MotorState, 'motor/state')
        self.mocap = LatestSample(self.sampler, PoseStamped, 'mocap/pose')
        # Brake commands come only on a change (two per hop): reliable, so no edge is lost;
        # the newest says whether the brake is engaged. The sim's brake_locked is true only
        # for the instant the flywheel locks, too short to see.
        self.brake = LatestSample(
            self.sampler,
            BrakeCommand,
            'brake/command',
            QoSProfile(depth=1, reliability=QoSReliabilityPolicy.RELIABLE),
        )

        self._lock = threading.Lock()
        self.brakes: deque = deque()  # (stamp ns, BrakeEvent) not yet sent
        self.metrics: deque = deque()
        n.create_subscription(
            BrakeEvent,
            'brake/events',
            lambda msg: self.brakes.append(msg),
            contract_qos('brake/events', 100),
        )
        n.create_subscription(GaitMetrics, 'gait/metrics', lambda m: self.metrics.append(m), 10)
        # every node's report (1/s each): the Diagnostics panel and the run's health
        self.reports: dict[str, dict] = {}
        self._reports_changed = False
        self._last_t_ns = 0
        n.create_subscription(
            DiagnosticArray, DIAGNOSTICS, self._on_diagnostics, contract_qos(DIAGNOSTICS, 20)
        )
        self.controller = AsyncParameterClient(n, CONTROLLER)
        self.controller.on_parameter_event(self._on_parameter_event)
        self.param_values: dict[str, float] = {}  # name on the viewer side -> value
        self._param_future = None
        self._next_param_poll = 0.0
        self._param_sent = 0.0

        self.trail: deque = deque()  # (t ns, x, y)
        self.frames = 0
        self.skipped = 0
        self.build_seconds = 0.0
        self.watchers: dict[str, int] = {}
        self.server = None
        self.channels = {}

    def _on_diagnostics(self, msg) -> None:
        reports = parse_array(msg)
        with self._lock:
            self.reports.update(reports)
            self._reports_changed = True

    def send_diagnostics(self) -> bool:
        """The newest reports on ``/diagnostics`` (DiagnosticArray layout) and the run's health
        on ``<ns>/view/health``, when a report came since the last frame; True if sent."""
        with self._lock:
            if not self._reports_changed:
                return False
            reports = dict(self.reports)
            self._reports_changed = False
        if not self.channels:
            return False
        t_ns = self._last_t_ns  # sim time stands still while the sim is paused: the last one
        self.channels['diagnostics'].log(diagnostic_array(reports, t_ns), log_time=t_ns)
        self.channels['health'].log(graph_health(reports), log_time=t_ns)
        return True

    # -- Foxglove -------------------------------------------------------------------------
    def start_server(self):
        import foxglove
        from foxglove.channels import FrameTransformChannel, SceneUpdateChannel
        from foxglove.websocket import Capability

        ns = self.namespace.rstrip('/')
        self.channels = {
            'scene': SceneUpdateChannel(f'{ns}/view/scene'),
            'tf': FrameTransformChannel(f'{ns}/view/tf'),
            'state': foxglove.Channel(f'{ns}/sim/state', schema=json_schema(STATE_FIELDS)),
            'motor': foxglove.Channel(f'{ns}/motor/state', schema=json_schema(MOTOR_FIELDS)),
            'brake': foxglove.Channel(f'{ns}/brake/events', schema=json_schema(BRAKE_FIELDS)),
            'metrics': foxglove.Channel(f'{ns}/gait/metrics', schema=json_schema(METRICS_FIELDS)),
            # the ROS layout in JSON, under its ROS type name: Foxglove's Diagnostics panels
            'diagnostics': foxglove.Channel(
                DIAGNOSTICS,
                schema=foxglove.Schema(
                    name='diagnostic_msgs/msg/DiagnosticArray',
                    encoding='jsonschema',
                    data=json.dumps({'type': 'object'}).encode(),
                ),
                message_encoding='json',
            ),
            'health': foxglove.Channel(f'{ns}/view/health'),
        }
        self.server = foxglove.start_server(
            name='robbit',
            host=self.host,
            port=self.port,
            capabilities=[Capability.Parameters, Capability.Time],
            server_listener=_Listener(self),
            message_backlog_size=self.backlog,
        )
        self.node.get_logger().info(
            f'Foxglove view on ws://{self.host}:{self.server.port} ({self.rate:g} frames/s; '
            f'parameters {", ".join(parameter_name(self.namespace, p) for p in TUNABLE)})'
        )
        return self.server

    def watched(self, key) -> bool:
        return self.watchers.get(self.channels[key].topic(), 0) > 0

    # -- parameters -------------------------------------------------------------------------
    def _viewer_name(self, name):
        return parameter_name(self.namespace, name)

    def _on_parameter_event(self, event: ParameterEvent):
        if event.node.rstrip('/').split('/')[-1] != CONTROLLER:
            return
        changed = {}
        for p in (*event.new_parameters, *event.changed_parameters):
            if p.name in TUNABLE:
                changed[self._viewer_name(p.name)] = float(p.value.double_value)
        if changed:
            self.param_values.update(changed)
            self._publish_parameters(changed)

    def _publish_parameters(self, values: dict):
        if self.server is not None and values:
            from foxglove.websocket import Parameter

            self.server.publish_parameter_values(
                [Parameter(k, value=float(v)) for k, v in values.items()]
            )

    def poll_parameters(self):
        """Fetch brake_trigger's torque/impulse_limit once it answers (no waiting)."""
        if self.param_values.keys() >= {self._viewer_name(p) for p in TUNABLE}:
            return
        now = time.monotonic()
        if self._param_future is not None and not self._param_future.done():
            # A reply can be lost while the service's reply endpoints are still matching:
            # ask again after PARAM_RETRY s instead of waiting for it forever.
            if now < self._param_sent + PARAM_RETRY:
                return
            self._param_future.cancel()
            self._param_future = None
            self._next_param_poll = 0.0
        if self._param_future is not None:
            result = self._param_future.result()
            self._param_future = None
            if result is not None and len(result.values) == len(TUNABLE):
                values = {
                    self._viewer_name(p): float(v.double_value)
                    for p, v in zip(TUNABLE, result.values)
                }
                self.param_values.update(values)
                self._publish_parameters(values)
                return
        if now >= self._next_param_poll:
            # (pushed back only when due: set at every frame, it never came due again if
            # brake_trigger's services were not discovered by the view's first frame)
            self._next_param_poll = now + 1.0
            if self.controller.services_are_ready():
                self._param_future = self.controller.get_parameters(list(TUNABLE))
                self._param_sent = now

    def current_parameters(self, names=()):
        from foxglove.websocket import Parameter

        names = names or [self._viewer_name(p) for p in TUNABLE]
        return [
            Parameter(n, value=float(self.param_values[n]))
            for n in names
            if n in self.param_values
        ]

    def set_parameters(self, parameters) -> list:
        """Set the viewer's values on brake_trigger; returns what is in effect afterwards."""
        wanted = {}
        for p in parameters:
            short = p.name.rsplit('.', 1)[-1]
            if p.name != self._viewer_name(short) or short not in TUNABLE:
                self._status(f'{p.name}: not a parameter of this view (have {TUNABLE})')
                continue
            value = p.get_value()
            if isinstance(value, bool) or not isinstance(value, int | float):
                self._status(f'{p.name}: needs a number, got {value!r}')
                continue
            if not math.isfinite(float(value)):
                self._status(f'{p.name}: needs a finite number, got {value!r}')
                continue
            wanted[short] = float(value)
        if wanted:
            done = threading.Event()
            future = self.controller.set_parameters(
                [RosParameter(k, RosParameter.Type.DOUBLE, v) for k, v in wanted.items()]
            )
            future.add_done_callback(lambda _f: done.set())
            if not done.wait(SET_TIMEOUT):
                self._status(
                    f'{CONTROLLER} did not answer within {SET_TIMEOUT:g} s; '
                    f'{", ".join(wanted)} unchanged'
                )
            else:
                results = future.result().results
                for (name, value), result in zip(wanted.items(), results):
                    if result.successful:
                        self.param_values[self._viewer_name(name)] = value
                        self.node.get_logger().info(f'set {CONTROLLER} {name} = {value:g}')
                    else:
                        self._status(f'{CONTROLLER} refused {name} = {value:g}: {result.reason}')
        return self.current_parameters([p.name for p in parameters])

    def _status(self, text):
        from foxglove.websocket import StatusLevel

        self.node.get_logger().warning(text)
        if self.server is not None:
            self.server.publish_status(text, StatusLevel.Warning)

    # -- frames ---------------------------------------------------------------------------
    def frame(self) -> bool:
        """Draw and send one frame from the newest samples; False when there was no state."""
        state = self.state.take()
        motor = self.motor.take()
        self.mocap.take()  # keeps self.mocap.last current
        self.brake.take()
        while self.brakes:
            event = self.brakes.popleft()
            if self.channels:
                self.channels['brake'].log(
                    as_dict(event, BRAKE_FIELDS), log_time=stamp_ns(event.header.stamp)
                )
        while self.metrics:
            msg = self.metrics.popleft()
            if self.channels:
                self.channels['metrics'].log(
                    as_dict(msg, METRICS_FIELDS), log_time=stamp_ns(msg.header.stamp)
                )
        self.send_diagnostics()  # also while the sim is paused (no state then)
        if state is None:
            return False
        started = time.perf_counter()
        t_ns = stamp_ns(state.header.stamp)
        self._last_t_ns = max(self._last_t_ns, t_ns)
        if self.trail and t_ns < self.trail[-1][0]:
            self.trail.clear()  # time went back: a new run or a replay loop
        self.trail.append((t_ns, float(state.x), float(state.y)))
        horizon = t_ns - int(self.trail_seconds * 1e9)
        while self.trail and self.trail[0][0] < horizon:
            self.trail.popleft()
        if self.server is not None:
            self.server.broadcast_time(t_ns)
        if self.channels:
            if self.watched('scene'):
                mocap = None
                last_pose = self.mocap.last
                if last_pose is not None and abs(stamp_ns(last_pose.header.stamp) - t_ns) < 0.5e9:
                    p, q = last_pose.pose.position, last_pose.pose.orientation
                    mocap = pose_to_planar((p.x, p.y, p.z), (q.x, q.y, q.z, q.w))
                update = build_scene(
                    self.geometry,
                    state,
                    t_ns,
                    [(px, py) for _, px, py in self.trail],
                    mocap,
                    braked=self.brake_engaged(t_ns),
                )
                self.channels['scene'].log(update, log_time=t_ns)
            if self.watched('tf'):
                self.channels['tf'].log(self._transform(state, t_ns), log_time=t_ns)
            if self.watched('state'):
                self.channels['state'].log(as_dict(state, STATE_FIELDS), log_time=t_ns)
            if motor is not None and self.watched('motor'):
                self.channels['motor'].log(
                    as_dict(motor, MOTOR_FIELDS), log_time=stamp_ns(motor.header.stamp)
                )
        self.frames += 1
        self.build_seconds += time.perf_counter() - started
        return True

    def brake_engaged(self, t_ns: int) -> bool:
        """The newest brake command engages the brake (and was given by sim time t_ns)."""
        last = self.brake.last
        return bool(last is not None and last.engage and stamp_ns(last.header.stamp) <= t_ns)

    def _transform(self, state, t_ns):
        from foxglove.messages import FrameTransform, Quaternion, Vector3

        cx, cy = scene.disc_centre(self.geometry, state.x, state.y, state.phi)
        q = scene.world_quaternion(state.phi)
        return FrameTransform(
            timestamp=_timestamp(t_ns),
            parent_frame_id=WORLD,
            child_frame_id=BODY_FRAME,
            translation=Vector3(x=float(cx), y=0.0, z=float(cy)),
            rotation=Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]),
        )

    def run(self, stop: threading.Event):
        """The frame loop on the wall clock: late frames are skipped, never made up."""
        period = 1.0 / self.rate
        next_frame = time.monotonic()
        while not stop.is_set() and self.context.ok():
            next_frame += period
            delay = next_frame - time.monotonic()
            if delay > 0:
                stop.wait(delay)
            elif delay < -period:
                skipped = int(-delay / period)
                self.skipped += skipped
                next_frame += skipped * period
            self.poll_parameters()
            self.frame()


class _Listener:
    """foxglove ServerListener: subscriptions (what to draw) and parameters."""

    def __init__(self, view: ViewNode):
        self.view = view

    def on_subscribe(self, client, channel):
        w = self.view.watchers
        w[channel.topic] = w.get(channel.topic, 0) + 1

    def on_unsubscribe(self, client, channel):
        w = self.view.watchers
        w[channel.topic] = max(0, w.get(channel.topic, 0) - 1)

    def on_get_parameters(self, client, param_names, request_id=None):
        return self.view.current_parameters(param_names)

    def on_set_parameters(self, client, parameters, request_id=None):
        return self.view.set_parameters(parameters)


def main(args=None) -> int:
    import signal

    from rclpy.experimental import EventsExecutor

    from robbit_common.params import answer_help
    from robbit_common.supervision import watch_supervisor

    answer_help('view', args)
    watch_supervisor()  # started by the stack or ros2 launch: go when it goes
    context = rclpy.Context()
    rclpy.init(args=args, context=context)
    signal.signal(signal.SIGHUP, signal.default_int_handler)  # a closed terminal: a clean stop
    view = None
    executor = None
    stop = threading.Event()
    status = 0
    try:
        view = ViewNode(context)
        executor = EventsExecutor(context=context)
        executor.add_node(view.node)
        spinner = threading.Thread(target=_spin, args=(executor, stop), daemon=True)
        spinner.start()
        try:
            view.start_server()
        except Exception as error:  # the SDK raises a RuntimeError for a busy port
            view.node.get_logger().fatal(
                f'cannot serve on {view.host}:{view.port}: {error} (choose --view-port)'
            )
            return 1
        started = time.monotonic()
        view.run(stop)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        stop.set()
        if view is not None:
            wall = time.monotonic() - started if 'started' in locals() else 0.0
            if view.frames:
                view.node.get_logger().info(
                    f'view: {view.frames} frames in {wall:.1f} s '
                    f'({view.frames / max(wall, 1e-9):.1f}/s), {view.skipped} skipped, '
                    f'{1e3 * view.build_seconds / view.frames:.2f} ms per frame; '
                    f'sim/state samples taken {view.state.taken}'
                )
            if view.server is not None:
                view.server.stop()
        if executor is not None:
            executor.shutdown()
        if view is not None:
            view.node.destroy_node()
            view.sampler.destroy_node()
        rclpy.try_shutdown(context=context)
    return status


def _spin(executor, stop):
    try:
        while not stop.is_set():
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception as error:
        print(f'view: executor stopped: {error}', file=sys.stderr)
    finally:
        stop.set()


if __name__ == '__main__':
    sys.exit(main())
