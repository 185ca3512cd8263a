"""The stack's own ROS node: sim time, graph discovery, the nodes' reports on /diagnostics, the
serial-link probes, the waits of the start-up phases and the figures of the run summary
(robbit_bringup.stack runs it).
"""

from __future__ import annotations

import math
import time

from robbit_bringup import graph
from robbit_bringup.supervisor import StackError

CONNECT_TIMEOUT = 30.0  # s of wall time for discovery of the whole graph


class Monitor:
    """The stack's own node: sim time, graph discovery, and the figures of the summary."""

    def __init__(self):
        from diagnostic_msgs.msg import DiagnosticArray
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import (
            QoSProfile,
            ReliabilityPolicy,
        )
        from rosgraph_msgs.msg import Clock

        from robbit_common.diagnostics import TOPIC as DIAGNOSTICS
        from robbit_common.diagnostics import parse_array
        from robbit_common.polled import PolledGroup, never_dispatched, take_all
        from robbit_common.qos import contract_qos
        from robbit_msgs.msg import BrakeEvent, RobotState

        self.context = rclpy.Context()
        rclpy.init(context=self.context, args=['--ros-args', '--disable-rosout-logs'])
        self.node = rclpy.create_node(
            'stack_monitor', namespace=graph.NAMESPACE, context=self.context
        )
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.sim_time = None
        from robbit_analysis.metrics import is_reset_jump

        self._is_reset_jump = is_reset_jump
        self._segment_start = None
        self.segments: list[tuple] = []  # (first, last) state of each segment ended by a reset
        self.first_state = None
        self.last_state = None
        self.events = []
        # The stack only needs the latest clock and state: best effort with a depth of 1, so
        # DDS drops what came in between two polls and this process does not compete with
        # the nodes for the CPU by handling 2000 callbacks a second.
        # Taken directly each turn (robbit_common.polled), never dispatched one by one.
        latest = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
        polled = PolledGroup()
        self._clock_sub = self.node.create_subscription(
            Clock, '/clock', never_dispatched, latest, callback_group=polled
        )
        self._state_sub = self.node.create_subscription(
            RobotState, 'sim/state', never_dispatched, latest, callback_group=polled
        )
        # Every node's counters, the latest report of each (its final one once it has gone):
        # the health line and the run summary come from these, never from the logs.
        self.reports: dict[str, dict] = {}
        self._parse_array = parse_array
        self._reports_sub = self.node.create_subscription(
            DiagnosticArray,
            DIAGNOSTICS,
            never_dispatched,
            contract_qos(DIAGNOSTICS, 500),  # reports queue while the stack stops the graph
            callback_group=polled,
        )
        self._take_all = take_all
        events_qos = contract_qos('brake/events', 100)
        self.node.create_subscription(BrakeEvent, 'brake/events', self.events.append, events_qos)
        self._rclpy = rclpy
        self._probes: set[str] = set()
        self._probe_subscriptions = []
        self.probe_counts: dict[str, int] = {}

    def probe(self, label: str, topic: str, msg_type, qos, accept=None) -> None:
        """Count messages on `topic` that `accept` (discounted in missing_endpoints)."""
        self._probes.add(graph.qualify(topic))
        self.probe_counts[label] = 0

        def count(msg, label=label):
            if accept is None or accept(msg):
                self.probe_counts[label] += 1

        self._probe_subscriptions.append(
            self.node.create_subscription(msg_type, topic, count, qos)
        )

    def end_probes(self) -> None:
        """Drop the probe subscriptions (a 1 kHz probe would cost the run CPU for nothing)."""
        for subscription in self._probe_subscriptions:
            self.node.destroy_subscription(subscription)
        self._probe_subscriptions.clear()
        self._probes.clear()

    def _on_clock(self, msg):
        self.sim_time = msg.clock.sec + msg.clock.nanosec * 1e-9

    def _on_state(self, msg):
        last = self.last_state
        if self.first_state is None:
            self.first_state = self._segment_start = msg
        elif self._is_reset(last, msg):
            self.segments.append((self._segment_start, last))
            self._segment_start = msg
        self.last_state = msg

    def _is_reset(self, last, msg) -> bool:
        """sim ~/reset between two polled states: back at the start pose at rest (exactly:
        the sim's reset state), or x jumped farther than the robot rolls."""
        first = self.first_state
        at_start = (
            msg.x == first.x
            and msg.x_dot == 0.0
            and msg.phi_dot == 0.0
            and msg.flywheel_velocity == 0.0
            and last.x != msg.x
        )
        dt = _seconds(msg.header.stamp) - _seconds(last.header.stamp)
        return at_start or bool(self._is_reset_jump(msg.x - last.x, dt))

    def run_segments(self) -> list[tuple]:
        """(first, last) polled state of each part of the run between resets."""
        if self.first_state is None:
            return []
        return [*self.segments, (self._segment_start, self.last_state)]

    def spin_once(self, timeout=0.05):
        """Wait `timeout` s, then handle what is ready (the latest sample of each stream)."""
        time.sleep(timeout)
        for msg in self._take_all(self._clock_sub):
            self._on_clock(msg)
        for msg in self._take_all(self._state_sub):
            self._on_state(msg)
        self.take_reports()
        # events, probes, service replies: a few dispatches (each builds a wait set)
        for _ in range(4):
            self.executor.spin_once(timeout_sec=0.0)

    def take_reports(self) -> None:
        """The /diagnostics reports that came since the last take (latest per node)."""
        for msg in self._take_all(self._reports_sub):
            self.reports.update(self._parse_array(msg))

    def report(self, node: str) -> dict:
        """The latest report of a node of the graph ({} before its first)."""
        return self.reports.get(graph.qualify(node), {})

    def missing_endpoints(self, publishers, subscribers) -> list[str]:
        missing = []
        for topic, count in publishers.items():
            have = self.node.count_publishers(topic)
            if have < count:
                missing.append(f'{topic}: {have}/{count} publishers')
        for topic, count in subscribers.items():
            have = self.node.count_subscribers(topic) - (1 if topic in self._own_topics() else 0)
            if have < count:
                missing.append(f'{topic}: {have}/{count} subscribers')
        return missing

    def _own_topics(self):
        return {
            '/clock',
            f'{graph.NAMESPACE}/sim/state',
            f'{graph.NAMESPACE}/brake/events',
            *self._probes,
        }

    def other_graph(self) -> list[str]:
        """What in this ROS domain belongs to another Robbit graph: /clock publishers, nodes
        in our namespace other than this one (empty when the domain is ours alone)."""
        found = []
        clocks = self.node.count_publishers('/clock')
        if clocks:
            found.append(f'/clock published by {clocks} node(s)')
        names = sorted(
            f'{ns.rstrip("/")}/{name}'
            for name, ns in self.node.get_node_names_and_namespaces()
            if ns == graph.NAMESPACE and name != self.node.get_name()
        )
        if names:
            shown = ', '.join(names[:4]) + (
                f' and {len(names) - 4} more' if len(names) > 4 else ''
            )
            found.append(f'nodes {shown}')
        return found

    def call_trigger(self, service: str, timeout: float = 2.0) -> bool | None:
        """Call a std_srvs/Trigger service if it exists; None when there is no such service."""
        from std_srvs.srv import Trigger

        client = self.node.create_client(Trigger, service)
        try:
            if not client.wait_for_service(timeout_sec=1.0):
                return None
            future = client.call_async(Trigger.Request())
            end = time.monotonic() + timeout
            while not future.done() and time.monotonic() < end:
                self.spin_once()
            return bool(future.done() and future.result().success)
        finally:
            self.node.destroy_client(client)

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        self._rclpy.try_shutdown(context=self.context)


def _seconds(stamp) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def summarize(monitor: Monitor, sim_seconds: float, wall_seconds: float) -> dict:
    events = sorted(monitor.events, key=lambda e: e.hop)
    # travel within each segment between ~/resets, never across a reset's jump back to the start
    segments = [b.x - a.x for a, b in monitor.run_segments()]
    distance = sum(segments)
    impulses = [e.impulse for e in events]
    return {
        'sim_time': sim_seconds,
        'wall_time': wall_seconds,
        'realtime_factor': sim_seconds / wall_seconds if wall_seconds > 0 else math.nan,
        'hops': len(events),
        'distance': distance,
        'segment_distances': segments,
        'average_speed': distance / sim_seconds if sim_seconds > 0 else math.nan,
        'mean_impulse_per_hop': sum(impulses) / len(impulses) if impulses else math.nan,
        'first_brake_time': (
            events[0].header.stamp.sec + events[0].header.stamp.nanosec * 1e-9
            if events
            else math.nan
        ),
    }


def format_summary(summary: dict) -> str:
    return (
        f'run summary: {summary["sim_time"]:.1f} s of sim time in {summary["wall_time"]:.1f} s '
        f'(real-time factor {summary["realtime_factor"]:.2f})\n'
        f'  hops {summary["hops"]}, distance {summary["distance"]:.3f} m, '
        f'average speed {summary["average_speed"]:.3f} m/s, '
        f'mean dzeta per hop {summary["mean_impulse_per_hop"]:.4f} N*m*s'
    ) + (
        f'\n  split at {len(summary["segment_distances"]) - 1} ~/reset(s): distance = travel '
        'within the segments ('
        + ', '.join(f'{d:.3f}' for d in summary['segment_distances'])
        + ' m), not last x - first x'
        if len(summary.get('segment_distances', ())) > 1
        else ''
    )


def probe_serial_links(monitor):
    """--hardware emulated: watch the two serial links come up (before any child starts).

    `encoder` flows once motor_driver has brought the emulated EPOS2 up (its cycle thread runs
    on the wall clock, before the sim starts). The servo link sends one command once the
    Arduino said READY (the safe width) and logs its OK: /rosout keeps the last messages
    (transient local), so a late match still sees it, where the single pulse on
    hw/servo/command could be missed.
    """
    from rcl_interfaces.msg import Log
    from rclpy.qos import (
        DurabilityPolicy,
        QoSProfile,
        ReliabilityPolicy,
        qos_profile_sensor_data,
    )

    from robbit_msgs.msg import EncoderState

    monitor.probe('encoder (EPOS2 cycling)', 'encoder', EncoderState, qos_profile_sensor_data)
    rosout = QoSProfile(
        depth=1000,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )
    monitor.probe(
        'brake servo OK (/rosout)',
        '/rosout',
        Log,
        rosout,
        lambda m: m.name.endswith('brake_trigger') and m.msg.startswith('servo W '),
    )


def wait_until(monitor, children, stop_requested, ready, phase, late, poll=0.1, tick=None):
    """Spin until ready() is true; one-line StackError if a child dies, a stop is asked for,
    or CONNECT_TIMEOUT passes (late() says what is still missing). tick() runs each turn."""
    end = time.monotonic() + CONNECT_TIMEOUT
    while not ready():
        for child in children:
            if not child.running():
                raise StackError(
                    f'{child.name} exited with code {child.proc.returncode} while {phase} '
                    f'(log: {child.log_path})'
                )
        if stop_requested.is_set():
            raise StackError(f'stopped while {phase}')
        if time.monotonic() > end:
            raise StackError(f'not done after {CONNECT_TIMEOUT:.0f} s while {phase}: {late()}')
        if tick is not None:
            tick()
        monitor.spin_once(poll)


def wait_for_serial_links(monitor, children, stop_requested):
    """Hold the sim until both serial links carry data (the EPOS2 cycles, the servo is up)."""

    def waiting():
        return [label for label, n in monitor.probe_counts.items() if n == 0]

    wait_until(
        monitor,
        children,
        stop_requested,
        lambda: not waiting(),
        'the serial links were coming up',
        lambda: (
            'nothing on '
            + ', '.join(waiting())
            + ' (see the motor_driver / brake_trigger / *_emulator logs)'
        ),
    )
    monitor.end_probes()
    print('stack: serial links up (EPOS2 cycling, brake servo READY)', flush=True)


def start_sim(monitor, children, stop_requested):
    """Make sure the sim's clock runs: with `autostart` it does by itself; otherwise call
    ~/start. A service call alone is not trusted: a response can be lost while the reply
    endpoints are still matching, so the test is the clock moving past t = 0."""
    service = f'{graph.NAMESPACE}/sim_node/start'
    next_call = [time.monotonic() + 2.0]  # an autostarting sim starts within this

    def call_start():
        if time.monotonic() > next_call[0]:
            if monitor.call_trigger(service) is False:
                print(f'stack: no answer from {service} yet; trying again')
            next_call[0] = time.monotonic() + 2.0

    wait_until(
        monitor,
        children,
        stop_requested,
        lambda: (monitor.sim_time or 0.0) > 0.0,
        'the sim was starting',
        lambda: 'the sim clock did not start',
        poll=0.05,
        tick=call_start,
    )


def wait_for_graph(monitor, nodes, children, stop_requested):
    """Spin until every expected endpoint of `nodes` is matched (or a child dies)."""
    publishers, subscribers = graph.expected_endpoints(nodes)
    wait_until(
        monitor,
        children,
        stop_requested,
        lambda: not monitor.missing_endpoints(publishers, subscribers),
        'the graph was starting',
        lambda: (
            'graph not connected: ' + '; '.join(monitor.missing_endpoints(publishers, subscribers))
        ),
    )
