"""`ros2 run robbit_bringup stack`: start the whole Robbit graph as separate processes.

For hosts without `ros2 launch` (and for tests and the demo): every node is started from its
installed executable (resolved the way `ros2 run` does), in the /robbit namespace, with the one
parameter file and `use_sim_time`. The stack waits until every expected publisher and
subscriber is matched (robbit_bringup.graph), starts the sim last, runs for --duration seconds
of sim time (or until Ctrl-C), forwards SIGINT/SIGTERM, stops the children in order (the sim
first, the recorder last so it sees everything), reports any child that died with its exit
code, and prints a summary of the run.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import pathlib
import signal
import subprocess
import sys
import threading
import time

from ament_index_python.packages import (
    PackageNotFoundError,
    get_package_prefix,
    get_package_share_directory,
)

from robbit_bringup import graph
from robbit_bringup.health import NodeHealth, format_health, run_health

STOP_TIMEOUT = 10.0  # s of wall time a child gets to exit after SIGINT before SIGKILL
CONNECT_TIMEOUT = 30.0  # s of wall time for discovery of the whole graph
ECHO_PROBLEMS = 5  # warning/error lines of a child echoed to our stdout (all are in its log)


class StackError(RuntimeError):
    """A failure the stack reports in one line and exits non-zero for."""


def resolve_executable(package: str, executable: str) -> pathlib.Path:
    """The file `ros2 run package executable` starts: <prefix>/lib/<package>/<executable>."""
    try:
        prefix = get_package_prefix(package)
    except PackageNotFoundError as exc:
        raise StackError(
            f'package {package!r} not found in AMENT_PREFIX_PATH: source ros2_ws/activate.sh '
            '(or the workspace setup) first'
        ) from exc
    path = pathlib.Path(prefix, 'lib', package, executable)
    if not (path.is_file() and os.access(path, os.X_OK)):
        raise StackError(f'{package} has no executable {executable!r} (looked at {path})')
    return path


def default_config() -> pathlib.Path:
    return pathlib.Path(get_package_share_directory('robbit_bringup'), 'config', 'robbit.yaml')


_PRIORITY_NOTED = []


def _raise_priority(pid: int, name: str) -> str:
    """Real-time scheduling for a control-path child; returns what it got ('' = nothing).

    SCHED_FIFO at graph.CONTROL_RT_PRIORITY first: a woken control-path thread then runs at
    once instead of waiting for the time slice of a busy process (CFS, even at nice -10, let
    the sample -> servo command latency reach 6-8 ms p99 beside two CPU hogs; FIFO 0.7-1.1
    ms). The kernel's RT throttling (sched_rt_runtime_us) still leaves the rest of the host
    5 % of each second should a node spin. Without the right (CAP_SYS_NICE / rtprio limit)
    nice CONTROL_NICE, else normal priority, with one line saying so. The child's threads
    inherit it as they start (the call comes before its Python has started any).
    """
    try:
        os.sched_setscheduler(pid, os.SCHED_FIFO, os.sched_param(graph.CONTROL_RT_PRIORITY))
        return f'SCHED_FIFO {graph.CONTROL_RT_PRIORITY}'
    except OSError as error:
        fifo_error = error.strerror
    try:
        os.setpriority(os.PRIO_PROCESS, pid, graph.CONTROL_NICE)
        got = what = f'nice {graph.CONTROL_NICE}'
    except OSError as error:
        got, what = '', f'normal priority ({error.strerror})'
    if not _PRIORITY_NOTED:
        _PRIORITY_NOTED.append(name)
        print(
            f'stack: control-path nodes run at {what}, not SCHED_FIFO {graph.CONTROL_RT_PRIORITY} '
            f'({fifo_error}); allow real-time priority (limits.conf "rtprio", or CAP_SYS_NICE) '
            'for prompt brake commands on a busy host',
            flush=True,
        )
    return got


class Child:
    """One node process; its output goes to a log file, warnings and errors to our stdout."""

    def __init__(
        self,
        spec: graph.NodeSpec,
        cmd: list[str],
        log_path: pathlib.Path,
        echo: bool,
        priority: bool = False,
    ):
        self.spec = spec
        self.log_path = log_path
        self.proc = subprocess.Popen(
            cmd,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            env={**os.environ, 'PYTHONUNBUFFERED': '1'},
            start_new_session=True,  # our signals reach it only when we forward them
        )
        scheduling = ''
        if priority and spec.name in graph.CONTROL_PATH:
            scheduling = _raise_priority(self.proc.pid, spec.name)
        self.problems = 0  # warning/error/fatal lines seen in the output
        self.health = NodeHealth()  # counts and trips its log reports
        self._thread = threading.Thread(target=self._pump, args=(echo,), daemon=True)
        self._thread.start()
        print(
            f'stack: started {spec.name} (pid {self.proc.pid}{", " if scheduling else ""}'
            f'{scheduling})',
            flush=True,
        )

    def _pump(self, echo: bool):
        with open(self.log_path, 'wb') as log:
            for line in self.proc.stdout:
                log.write(line)
                log.flush()
                text = line.decode(errors='replace').rstrip()
                self.health.feed(text)
                problem = '[WARN]' in text or '[ERROR]' in text or '[FATAL]' in text
                if problem:
                    self.problems += 1
                if echo or (problem and self.problems <= ECHO_PROBLEMS) or '[FATAL]' in text:
                    print(f'[{self.spec.name}] {text}', flush=True)
                elif problem and self.problems == ECHO_PROBLEMS + 1:
                    print(f'[{self.spec.name}] (further warnings and errors: {self.log_path})')

    @property
    def name(self) -> str:
        return self.spec.name

    def running(self) -> bool:
        return self.proc.poll() is None

    def stop(self) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(STOP_TIMEOUT)
            except subprocess.TimeoutExpired:
                print(f'stack: {self.name} did not exit within {STOP_TIMEOUT:.0f} s; killing it')
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(5)
        self._thread.join(5)
        return self.proc.returncode


class Monitor:
    """The stack's own node: sim time, graph discovery, and the figures of the summary."""

    def __init__(self):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import (
            DurabilityPolicy,
            QoSProfile,
            ReliabilityPolicy,
        )
        from rosgraph_msgs.msg import Clock

        from robbit_control.polled import PolledGroup, never_dispatched, take_all
        from robbit_msgs.msg import BrakeEvent, RobotState

        self.context = rclpy.Context()
        rclpy.init(context=self.context, args=['--ros-args', '--disable-rosout-logs'])
        self.node = rclpy.create_node(
            'stack_monitor', namespace=graph.NAMESPACE, context=self.context
        )
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.sim_time = None
        self.first_state = None
        self.last_state = None
        self.events = []
        # The stack only needs the latest clock and state: best effort with a depth of 1, so
        # DDS drops what came in between two polls and this process does not compete with
        # the nodes for the CPU by handling 2000 callbacks a second.
        # Taken directly each turn (robbit_control.polled), never dispatched one by one.
        latest = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
        polled = PolledGroup()
        self._clock_sub = self.node.create_subscription(
            Clock, '/clock', never_dispatched, latest, callback_group=polled
        )
        self._state_sub = self.node.create_subscription(
            RobotState, 'sim/state', never_dispatched, latest, callback_group=polled
        )
        self._take_all = take_all
        events_qos = QoSProfile(
            depth=100,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
        )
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
        if self.first_state is None:
            self.first_state = msg
        self.last_state = msg

    def spin_once(self, timeout=0.05):
        """Wait `timeout` s, then handle what is ready (the latest sample of each stream)."""
        time.sleep(timeout)
        for msg in self._take_all(self._clock_sub):
            self._on_clock(msg)
        for msg in self._take_all(self._state_sub):
            self._on_state(msg)
        # events, probes, service replies: a few dispatches (each builds a wait set)
        for _ in range(4):
            self.executor.spin_once(timeout_sec=0.0)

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


def summarize(monitor: Monitor, sim_seconds: float, wall_seconds: float) -> dict:
    events = sorted(monitor.events, key=lambda e: e.hop)
    distance = 0.0
    if monitor.first_state is not None and monitor.last_state is not None:
        distance = monitor.last_state.x - monitor.first_state.x
    impulses = [e.impulse for e in events]
    return {
        'sim_time': sim_seconds,
        'wall_time': wall_seconds,
        'realtime_factor': sim_seconds / wall_seconds if wall_seconds > 0 else math.nan,
        'hops': len(events),
        'distance': distance,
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
    )


def parse_args(argv):
    parser = argparse.ArgumentParser(
        prog='stack', description='Run the simulated Robbit: every node as its own process.'
    )
    parser.add_argument('--duration', type=float, default=20.0, help='sim time to run [s]')
    parser.add_argument('--pacing', choices=('realtime', 'max', 'lockstep'), default='realtime')
    parser.add_argument('--realtime-factor', type=float, default=1.0)
    parser.add_argument('--config', type=pathlib.Path, help='parameter YAML for every node')
    record = parser.add_mutually_exclusive_group()
    record.add_argument('--record', type=pathlib.Path, metavar='BAG', help='bag path (.mcap)')
    record.add_argument('--no-record', action='store_true', help='run without the recorder')
    parser.add_argument(
        '--hardware',
        choices=('sim', 'emulated', 'real'),
        default='sim',
        help='sim: hw/* topics; emulated: serial drivers against device emulators on ptys',
    )
    parser.add_argument('--name', help='run name (default: a timestamp); bag runs/<name>.mcap')
    parser.add_argument('--runs-dir', type=pathlib.Path, default=pathlib.Path('runs'))
    parser.add_argument('--summary-json', type=pathlib.Path, help='also write the summary here')
    parser.add_argument('--verbose', action='store_true', help="echo every node's output")
    parser.add_argument(
        '--view',
        action='store_true',
        help='serve the live Foxglove view on ws://127.0.0.1:PORT (docs/view.md)',
    )
    parser.add_argument(
        '--view-port', type=int, default=8765, metavar='PORT', help='port of --view (8765)'
    )
    parser.add_argument(
        '-p',
        '--param',
        action='append',
        default=[],
        metavar='NODE:NAME:=VALUE',
        help='override one parameter, e.g. -p brake_trigger:torque:=0.2 (repeatable)',
    )
    args = parser.parse_args(argv)
    if not (args.duration > 0 and math.isfinite(args.duration)):
        parser.error('--duration must be a positive number of seconds')
    if not (args.realtime_factor > 0 and math.isfinite(args.realtime_factor)):
        parser.error('--realtime-factor must be positive')
    if args.hardware == 'emulated' and args.pacing == 'lockstep':
        parser.error(
            '--pacing lockstep does not apply to --hardware emulated: the serial drivers cycle '
            'at their own rate on the wall clock; use realtime'
        )
    if not 0 <= args.view_port <= 65535:
        parser.error('--view-port must be in 0..65535')
    if args.hardware == 'real':
        parser.error(
            '--hardware real runs the drivers against the robot, not the sim: see '
            'docs/hardware.md (ros2 run robbit_control motor_driver/brake_trigger with ports)'
        )
    return args


def parse_overrides(items) -> dict[str, list[tuple[str, str]]]:
    overrides: dict[str, list[tuple[str, str]]] = {}
    for item in items:
        node, sep, rest = item.partition(':')
        name, sep2, value = rest.partition(':=')
        if not (sep and sep2 and node and name):
            raise StackError(f'bad -p {item!r}: expected NODE:NAME:=VALUE')
        overrides.setdefault(node, []).append((name, value))
    return overrides


def run(args) -> int:
    config = args.config or default_config()
    if not pathlib.Path(config).is_file():
        raise StackError(f'parameter file {config} does not exist')
    from robbit_control.params import StartupError, check_params_file

    try:
        check_params_file(config)  # before any node starts: one line instead of one per node
    except StartupError as error:
        raise StackError(str(error)) from None
    name = args.name or time.strftime('%Y%m%d-%H%M%S')
    args.runs_dir.mkdir(parents=True, exist_ok=True)
    log_dir = args.runs_dir / f'{name}.logs'
    log_dir.mkdir(parents=True, exist_ok=True)
    bag = None if args.no_record else (args.record or args.runs_dir / f'{name}.mcap')
    ports = {}
    if args.hardware == 'emulated':
        ports = {'epos2': str(log_dir / 'epos2.pty'), 'servo': str(log_dir / 'servo.pty')}
    nodes = graph.sim_graph(
        record=bag is not None,
        hardware=args.hardware,
        ports=ports,
        view_port=args.view_port if args.view else None,
    )
    overrides = parse_overrides(args.param)
    if args.view:
        from robbit_analysis.scene import geometry_overrides

        overrides.setdefault('view', [])[:0] = geometry_overrides(config)
    unknown = set(overrides) - {n.name for n in nodes}
    if unknown:
        raise StackError(f'-p names unknown node(s): {", ".join(sorted(unknown))}')
    for node_name, values in graph.pacing_parameters(args.pacing, args.realtime_factor).items():
        overrides.setdefault(node_name, [])[:0] = list(values.items())
    if bag is not None:
        bag = pathlib.Path(bag)
        bag.parent.mkdir(parents=True, exist_ok=True)
        overrides.setdefault('recorder', [])[:0] = [
            ('output', str(bag)),
            ('run_parameters', str(pathlib.Path(config).resolve())),
        ]

    commands = {
        n.name: [
            str(resolve_executable(n.package, n.executable)),
            *graph.ros_arguments(n, config, overrides.get(n.name, ())),
        ]
        for n in nodes
    }
    stop_requested = threading.Event()

    def on_signal(signum, _frame):
        if not stop_requested.is_set():
            print(f'stack: {signal.Signals(signum).name} received, stopping the graph')
        stop_requested.set()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)

    # realtime: the sample -> brake path first when the host is busy. Not in lockstep: there
    # the graph runs flat out and a recorder of lower priority would fall behind.
    priority = args.pacing == 'realtime'
    monitor = Monitor()
    if args.hardware == 'emulated':
        _probe_serial_links(monitor)
    children: list[Child] = []
    died: list[tuple[str, int]] = []
    summary = None
    sim_start = None
    bag_existed = bag is not None and bag.exists()
    try:
        sim = nodes[-1]
        # Everything but the sim first: when the clock starts, every subscriber is matched.
        for spec in nodes[:-1]:
            children.append(
                Child(
                    spec, commands[spec.name], log_dir / f'{spec.name}.log', args.verbose, priority
                )
            )
        _wait_for_graph(monitor, nodes[:-1], children, stop_requested)
        if args.hardware == 'emulated':
            _wait_for_serial_links(monitor, children, stop_requested)
        # The sim holds t = 0 until every /clock subscriber now in the graph has matched it:
        # a node whose clock starts late would see time jump and trip its watchdog, and
        # lockstep runs would stop being identical.
        clock_subscribers = monitor.node.count_subscribers('/clock')
        sim_command = [
            *commands[sim.name],
            '-p',
            f'wait_for_clock_subscribers:={clock_subscribers}',
        ]
        children.append(
            Child(sim, sim_command, log_dir / f'{sim.name}.log', args.verbose, priority)
        )
        _wait_for_graph(monitor, nodes, children, stop_requested)
        _start_sim(monitor, children, stop_requested)
        print(
            f'stack: graph connected ({len(children)} nodes); running {args.duration:g} s of '
            f'sim time, pacing {args.pacing}' + (f', recording {bag}' if bag else '')
        )
        wall_start, sim_start = None, None
        next_report = 5.0
        while not stop_requested.is_set():
            monitor.spin_once()
            for child in children:
                if not child.running():
                    died.append((child.name, child.proc.returncode))
            if died:
                break
            if monitor.sim_time is None:
                continue
            if sim_start is None:
                wall_start, sim_start = time.monotonic(), monitor.sim_time
            elapsed = monitor.sim_time - sim_start
            if elapsed >= next_report:
                hops = len(monitor.events)
                x = monitor.last_state.x if monitor.last_state else math.nan
                rtf = elapsed / max(time.monotonic() - wall_start, 1e-9)
                print(f'stack: t={elapsed:5.1f} s  x={x:6.3f} m  hops={hops:3d}  RTF={rtf:.2f}')
                next_report += 5.0
            if elapsed >= args.duration:
                break
        if sim_start is not None:
            summary = summarize(
                monitor, monitor.sim_time - sim_start, time.monotonic() - wall_start
            )
    finally:
        # The sim first (nothing new is produced), the recorder last (it sees everything);
        # device emulators after the drivers, which zero the current through them on exit.
        order = sorted(
            children,
            key=lambda c: (
                c.name != 'sim_node',
                c.name == 'recorder',
                c.spec.executable.endswith('_emulator'),
            ),
        )
        codes = {}
        for child in order:
            was_running = child.running()
            codes[child.name] = child.stop()
            if not was_running and child.name not in dict(died):
                died.append((child.name, codes[child.name]))
        monitor.close()
        if bag is not None and sim_start is None and not bag_existed:
            _discard_unstarted_bag(bag)
    for child in children:
        if child.problems > ECHO_PROBLEMS:
            print(
                f'stack: {child.name} logged {child.problems} warnings/errors ({child.log_path})'
            )
    for name_, code in died:
        print(f'stack: {name_} exited early with code {code} (log: {log_dir / (name_ + ".log")})')
    failed = {n: c for n, c in codes.items() if c not in (0, -signal.SIGINT)}
    for name_, code in failed.items():
        if name_ not in dict(died):
            print(f'stack: {name_} exited with code {code} (log: {log_dir / (name_ + ".log")})')
    if summary is not None:
        summary.update({'bag': str(bag) if bag else None, 'logs': str(log_dir)})
        summary['health'] = run_health({c.name: c.health for c in children}, graph.NAMESPACE)
        print(format_summary(summary))
        print(format_health(summary['health']))
        if bag:
            print(f'  bag: {bag}')
        if args.summary_json:
            args.summary_json.write_text(json.dumps(summary, indent=2))
    return 1 if (died or failed or summary is None) else 0


def _discard_unstarted_bag(bag: pathlib.Path) -> None:
    """A run whose sim clock never moved recorded nothing of a run: its bag (the recorder's
    header and metadata, ~20 KB) would only be mistaken for one. Removed, and said so."""
    try:
        bag.unlink()
    except FileNotFoundError:
        return
    print(f'stack: removed {bag}: the run never started')


def _probe_serial_links(monitor):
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


def _wait_until(monitor, children, stop_requested, ready, phase, late, poll=0.1, tick=None):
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


def _wait_for_serial_links(monitor, children, stop_requested):
    """Hold the sim until both serial links carry data (the EPOS2 cycles, the servo is up)."""

    def waiting():
        return [label for label, n in monitor.probe_counts.items() if n == 0]

    _wait_until(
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


def _start_sim(monitor, children, stop_requested):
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

    _wait_until(
        monitor,
        children,
        stop_requested,
        lambda: (monitor.sim_time or 0.0) > 0.0,
        'the sim was starting',
        lambda: 'the sim clock did not start',
        poll=0.05,
        tick=call_start,
    )


def _wait_for_graph(monitor, nodes, children, stop_requested):
    """Spin until every expected endpoint of `nodes` is matched (or a child dies)."""
    publishers, subscribers = graph.expected_endpoints(nodes)
    _wait_until(
        monitor,
        children,
        stop_requested,
        lambda: not monitor.missing_endpoints(publishers, subscribers),
        'the graph was starting',
        lambda: (
            'graph not connected: ' + '; '.join(monitor.missing_endpoints(publishers, subscribers))
        ),
    )


def main(argv=None):
    args = parse_args(sys.argv[1:] if argv is None else argv)
    try:
        return run(args)
    except StackError as exc:
        print(f'stack: error: {exc}', file=sys.stderr)
        return 1


if __name__ == '__main__':
    sys.exit(main())
