"""`ros2 run robbit_bringup stack`: start the whole Robbit graph as separate processes.

For hosts without `ros2 launch` (and for tests and the demo): every node is started from its
installed executable (resolved the way `ros2 run` does), in the /robbit namespace, with the one
parameter file and `use_sim_time`. The stack waits until every expected publisher and
subscriber is matched (robbit_bringup.graph), starts the sim last, runs for --duration seconds
of sim time (or until Ctrl-C), forwards SIGINT/SIGTERM, stops the children in order (the sim
first, the recorder last so it sees everything), reports any child that died with its exit
code, and prints a summary of the run.

Here the command line and the run's phases; the process supervisor is
robbit_bringup.supervisor, the stack's ROS node (discovery, waits, summary figures)
robbit_bringup.monitor.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import pathlib
import signal
import subprocess
import sys
import time

from ament_index_python.packages import get_package_share_directory
import yaml

from robbit_bringup import graph
from robbit_bringup.health import NodeHealth, cpu_times, format_health, run_health, steal_percent
from robbit_bringup.monitor import (
    Monitor,
    format_summary,
    probe_serial_links,
    start_sim,
    summarize,
    wait_for_graph,
    wait_for_serial_links,
)
from robbit_bringup.supervisor import (
    Child,
    StackError,
    place,
    report_exits,
    resolve_executable,
    stop_in_order,
)
from robbit_common.stop_flag import StopFlag


def default_config() -> pathlib.Path:
    return pathlib.Path(get_package_share_directory('robbit_bringup'), 'config', 'robbit.yaml')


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
    _recorder_arguments(parser)
    parser.add_argument('--name', help='run name (default: a timestamp); bag runs/<name>.mcap')
    parser.add_argument('--runs-dir', type=pathlib.Path, default=pathlib.Path('runs'))
    parser.add_argument('--summary-json', type=pathlib.Path, help='also write the summary here')
    parser.add_argument('--verbose', action='store_true', help="echo every node's output")
    parser.add_argument(
        '--no-keep-awake',
        action='store_true',
        help="lockstep: let the control path's CPU idle between hand-offs (slower on a VM)",
    )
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


# The recorder's rosbag2 options: flag -> (recorder parameter, type); docs/analysis.md.
RECORDER_FLAGS = {
    'max_bag_size': int,
    'max_bag_duration': float,
    'snapshot_mode': bool,
    'max_cache_size': int,
    'max_cache_duration': float,
    'start_paused': bool,
    'regex': str,
    'exclude_regex': str,
    'exclude_topics': list,
}


def _recorder_arguments(parser) -> None:
    """The recorder's options, named as ``ros2 bag record`` names them."""
    group = parser.add_argument_group(
        'recorder (ros2 bag record options; a split or snapshot bag is a directory runs/<name>/)'
    )
    group.add_argument(
        '--max-bag-size', type=int, metavar='BYTES', help='split files at this size'
    )
    group.add_argument('--max-bag-duration', type=float, metavar='S', help='split files every S s')
    group.add_argument(
        '--snapshot-mode',
        action='store_true',
        default=None,
        help='keep the last messages in memory; write them on the recorder ~/snapshot service',
    )
    group.add_argument('--max-cache-size', type=int, metavar='BYTES', help='snapshot cache size')
    group.add_argument('--max-cache-duration', type=float, metavar='S', help='snapshot window')
    group.add_argument(
        '--start-paused',
        action='store_true',
        default=None,
        help='the recorder starts paused (its ~/resume starts writing)',
    )
    group.add_argument('--regex', help='also record topics matching this')
    group.add_argument('--exclude-regex', help='never record topics matching this')
    group.add_argument('--exclude-topics', nargs='+', metavar='TOPIC', help='never these')


def recorder_overrides(args) -> list[tuple[str, object]]:
    """(parameter, value) for the recorder from the stack's recorder flags that were given."""
    out = []
    for name, kind in RECORDER_FLAGS.items():
        value = getattr(args, name, None)
        if value is None:
            continue
        if kind in (int, float) and not (math.isfinite(value) and value >= 0):
            raise StackError(f'--{name.replace("_", "-")} must be >= 0, got {value}')
        if kind is str:  # YAML-quoted: a regex such as [a-z]+ is no list
            value = "'" + value.replace("'", "''") + "'"
        out.append((name, value))
    return out


def splits(args) -> bool:
    """Whether the recording is a bag directory (split or snapshot), not one file."""
    return bool(args.max_bag_size or args.max_bag_duration or args.snapshot_mode)


def parse_overrides(items) -> dict[str, list[tuple[str, str]]]:
    overrides: dict[str, list[tuple[str, str]]] = {}
    for item in items:
        node, sep, rest = item.partition(':')
        name, sep2, value = rest.partition(':=')
        if not (sep and sep2 and node and name):
            raise StackError(f'bad -p {item!r}: expected NODE:NAME:=VALUE')
        overrides.setdefault(node, []).append((name, value))
    return overrides


MAX_DOMAIN_ID = 232  # Fast DDS's default port mapping holds domains 0..232


def check_domain_id(environ=None) -> int:
    """The ROS domain of this run (ROS_DOMAIN_ID, 0 when unset or empty); StackError naming
    the variable when it is not a domain id (rcl took -1 as domain 0, past the one graph per
    domain lock; 'abc' ended in a traceback)."""
    text = (os.environ if environ is None else environ).get('ROS_DOMAIN_ID', '').strip()
    if not text:
        return 0
    if not text.isdigit() or int(text) > MAX_DOMAIN_ID:
        raise StackError(
            f'ROS_DOMAIN_ID={text!r} is not a ROS domain id: set a whole number 0..'
            f'{MAX_DOMAIN_ID} (e.g. ROS_DOMAIN_ID=7 robbit-stack ...), or unset it for domain 0'
        )
    return int(text)


def check_run_name(name: str) -> str:
    """A run name is a plain file name: the run's files stay inside --runs-dir."""
    if (
        not name
        or name in ('.', '..')
        or pathlib.PurePath(name).name != name
        or '/' in name
        or '\0' in name
        or name.startswith('-')
    ):
        raise StackError(
            f"--name {name!r} is not a plain run name: it names the run's files inside "
            '--runs-dir (letters, digits, "-", "_", "."; no "/" or "..")'
        )
    return name


def writable_dir(path: pathlib.Path, what: str) -> pathlib.Path:
    """``path`` made if needed and proved writable (a file created and removed in it);
    StackError with the reason in one line (a file, /proc, a read-only file system, ...)."""
    import tempfile

    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=path, prefix='.robbit-probe-'):
            pass
    except FileExistsError:
        raise StackError(f'{what} {path}: not a directory') from None
    except OSError as error:
        raise StackError(
            f'{what} {path}: cannot write there ({error.strerror or error})'
        ) from None
    return path


def check_config_sections(config, nodes) -> None:
    """Every node section of the parameter file applies to a node the stack can start (any
    --hardware, --view): a misspelt section would leave its node on defaults, silently
    (rcl ignores a section that matches no node). The same rule as -p's node names."""
    import difflib

    from robbit_common.params import params_file_sections, section_matches

    names = sorted(graph.qualify(n.name) for n in nodes)
    for section in params_file_sections(config):
        if any(section_matches(section, name) for name in names):
            continue
        close = difflib.get_close_matches(section, names, n=1)
        hint = f" (did you mean '{close[0]}'?)" if close else ''
        raise StackError(
            f"parameter file {config}: section '{section}' matches no node of the graph{hint}; "
            f'the nodes are {", ".join(names)}'
        )


def check_watchdog_feed(config, overrides, pacing: str) -> None:
    """brake_trigger's setpoint heartbeat must stay below motor_driver's watchdog timeout
    (docs/control.md): each node holds its own rule at run time, this one spans two nodes,
    so the stack checks it before they start (YAML, then -p, then the pacing's values)."""
    from robbit_common.params import params_file_values
    from robbit_common.ros_args import parse_parameter_value
    from robbit_control.brake_trigger import SETPOINT_HEARTBEAT
    from robbit_control.motor_driver import WATCHDOG_TIMEOUT

    def value(node: str, name: str, default: float) -> float:
        found = params_file_values(config, graph.qualify(node)).get(name, default)
        for key, text in overrides.get(node, ()):
            if key == name:
                found = parse_parameter_value(text)
        for key, given in graph.pacing_parameters(pacing).get(node, {}).items():
            if key == name:
                found = given
        try:
            return float(found)
        except (TypeError, ValueError):
            return default  # the node itself refuses a value that is not a number

    heartbeat = value('brake_trigger', 'setpoint_heartbeat', SETPOINT_HEARTBEAT)
    timeout = value('motor_driver', 'watchdog_timeout', WATCHDOG_TIMEOUT)
    if heartbeat > 0.0 and heartbeat >= timeout:
        raise StackError(
            f'brake_trigger setpoint_heartbeat {heartbeat:g} s must stay below motor_driver '
            f'watchdog_timeout {timeout:g} s: the watchdog would trip between two heartbeats'
        )


def _check_taken(name: str, runs_dir: pathlib.Path, bag) -> None:
    """A run name already used in --runs-dir (or a --record bag that exists) is refused
    before anything starts: the earlier run's bag and logs stay as they are."""
    logs = runs_dir / f'{name}.logs'
    earlier = (bag, runs_dir / f'{name}.mcap', runs_dir / name)  # runs/<name>/: a split bag
    found = [str(p) for p in earlier if p is not None and p.exists()]
    if logs.is_dir() and any(logs.iterdir()):
        found.append(str(logs))
    if found:
        raise StackError(
            f'run name {name!r} is taken: {", ".join(dict.fromkeys(found))} exist(s); choose '
            'another --name (or --record BAG), or remove the earlier run'
        )


def _plan(args):
    """Everything decided before a process starts: config, names, bag, per-node commands; each
    problem one line, before anything is made."""
    check_domain_id()
    config = pathlib.Path(args.config or default_config())
    if not config.exists():
        raise StackError(f'parameter file {config} does not exist')
    if not config.is_file():
        raise StackError(f'parameter file {config} is not a file')
    from robbit_common.params import StartupError, check_params_file

    try:
        check_params_file(config)  # before any node starts: one line instead of one per node
        check_config_sections(config, graph.all_nodes())
    except StartupError as error:
        raise StackError(str(error)) from None
    name = check_run_name(args.name or time.strftime('%Y%m%d-%H%M%S'))
    bag = None if args.no_record else (args.record or args.runs_dir / f'{name}.mcap')
    if bag is not None:
        bag = pathlib.Path(bag)
        if splits(args):
            from robbit_bag.layout import split_directory

            bag = split_directory(bag)  # runs/<name>/: metadata.yaml + <name>_N.mcap
        elif bag.is_dir():
            raise StackError(f'--record {bag}: a directory, not a bag file')
    _check_taken(name, args.runs_dir, bag)
    writable_dir(args.runs_dir, '--runs-dir')
    if bag is not None:
        writable_dir(bag.parent, "--record: the bag's directory")
    if args.summary_json is not None:
        writable_dir(args.summary_json.parent, '--summary-json: its directory')
    log_dir = args.runs_dir / f'{name}.logs'
    log_dir.mkdir(parents=True, exist_ok=True)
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
    check_watchdog_feed(config, overrides, args.pacing)
    for node_name, values in graph.pacing_parameters(args.pacing, args.realtime_factor).items():
        for key, _value in values.items():
            if key in {k for k, _ in overrides.get(node_name, ())}:
                flag = '--pacing' if key == 'pacing' else '--pacing/--realtime-factor'
                raise StackError(
                    f'-p {node_name}:{key} is set by the stack for --pacing {args.pacing}: use '
                    f'{flag} instead'
                )
        overrides.setdefault(node_name, [])[:0] = list(values.items())
    if bag is not None:
        # the bag records what the nodes ran with: the file plus pacing and -p overrides
        effective = log_dir / 'parameters.yaml'
        overrides.setdefault('recorder', [])[:0] = [
            ('output', str(bag)),
            ('run_parameters', str(effective.resolve())),
            *recorder_overrides(args),
        ]
        base = yaml.safe_load(config.read_text()) or {}
        effective.write_text(
            yaml.safe_dump(graph.effective_parameters(base, nodes, overrides), sort_keys=False)
        )
    elif recorder_overrides(args):
        raise StackError('recorder options given with --no-record')

    commands = {
        n.name: [
            str(resolve_executable(n.package, n.executable)),
            *graph.ros_arguments(n, config, overrides.get(n.name, ())),
        ]
        for n in nodes
    }
    return nodes, commands, bag, log_dir


def _stop_on_signals() -> StopFlag:
    stop_requested = StopFlag()

    def on_signal(signum, _frame):
        # the flag first: a second signal inside the print then prints nothing
        first = not stop_requested.is_set()
        stop_requested.set()
        if first:
            print(f'stack: {signal.Signals(signum).name} received, stopping the graph')

    # SIGHUP too: a closed terminal stops the run like Ctrl-C (before, the stack died with 129
    # and left its nodes running)
    for signum in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(signum, on_signal)
    return stop_requested


class _SafeStream:
    """stdout/stderr that outlive their terminal: after a hang-up (SIGHUP) or a closed pipe a
    write fails with EIO/EPIPE; the stack must still stop its graph in order, so the text is
    dropped instead of a traceback in the middle of the stop."""

    def __init__(self, stream) -> None:
        self._stream = stream
        self.broken = False

    def write(self, text: str) -> int:
        if not self.broken:
            try:
                return self._stream.write(text)
            except (OSError, ValueError):
                self.broken = True
        return len(text)

    def flush(self) -> None:
        if not self.broken:
            try:
                self._stream.flush()
            except (OSError, ValueError):
                self.broken = True

    def __getattr__(self, name):
        return getattr(self._stream, name)


def _start_graph(
    args, nodes, commands, log_dir, monitor, children, stop_requested, placement
) -> None:
    """Everything but the sim, then the sim once they are matched; returns with the clock up.
    Each child starts on its CPUs (``placement``, from _claim_placement)."""
    # realtime: the sample -> brake path first when the host is busy. Not in lockstep: there
    # the graph runs flat out and a recorder of lower priority would fall behind.
    priority = args.pacing == 'realtime'
    sim = nodes[-1]

    # Everything but the sim first: when the clock starts, every subscriber is matched.
    def cpus(spec):
        if placement is None:
            return None
        return placement[0] if spec.name in graph.CONTROL_PATH else placement[1]

    for spec in nodes[:-1]:
        log = log_dir / f'{spec.name}.log'
        children.append(
            Child(spec, commands[spec.name], log, args.verbose, priority, cpus=cpus(spec))
        )
    wait_for_graph(monitor, nodes[:-1], children, stop_requested)
    if args.hardware == 'emulated':
        wait_for_serial_links(monitor, children, stop_requested)
    # The sim holds t = 0 until every /clock subscriber now in the graph has matched it:
    # a node whose clock starts late would see time jump and trip its watchdog, and
    # lockstep runs would stop being identical.
    clock_subscribers = monitor.node.count_subscribers('/clock')
    sim_command = [
        *commands[sim.name],
        '-p',
        f'wait_for_clock_subscribers:={clock_subscribers}',
    ]
    log = log_dir / f'{sim.name}.log'
    children.append(Child(sim, sim_command, log, args.verbose, priority, cpus=cpus(sim)))
    wait_for_graph(monitor, nodes, children, stop_requested)
    start_sim(monitor, children, stop_requested)


DOMAIN_LISTEN = 1.0  # s of wall time the stack listens for another graph before it starts
GRAPH_CHECK_PERIOD = 0.5  # s of wall time between two looks for a second /clock during a run
GRAPH_FAULT: list[str] = []  # why the run stopped early (a second graph), if it did


def _raise_control_path(children, elapsed: float) -> None:
    """The control path at real-time priority now, with one line saying what it got."""
    got = {c.name: c.raise_priority() for c in children if c.priority_wanted}
    for scheduling in sorted(set(got.values())):
        names = ', '.join(n for n, s in got.items() if s == scheduling)
        print(f'stack: {names} now at {scheduling} (t = {elapsed:.1f} s)', flush=True)


def _claim_placement(nodes):
    """(the control path's CPU, the other CPUs) for this run, or None: the highest CPU no
    other stack on the host has claimed (graph.cpu_placement; a lock file per CPU, held for
    the life of the stack), said in one line. A vCPU's descheduling then stops the whole
    chain at once."""
    cpus = os.sched_getaffinity(0)
    taken = []
    while True:
        placement = graph.cpu_placement(cpus, taken)
        if placement is None:
            if len(cpus) > 1:
                print(
                    f"stack: every CPU ({_cpus(cpus)}) already runs another stack's control "
                    'path: this graph keeps every CPU',
                    flush=True,
                )
            return None
        control, rest = placement
        claim = _claim_cpu(control)
        if claim is not None:
            CPU_CLAIM.append(claim)
            break
        taken.append(control)
    OWN_CPUS[:] = [cpus]  # given back when the run ends (demo runs the stack in-process)
    place(os.getpid(), rest)  # the stack itself (its monitor, the log pumps) with the rest
    path = [n.name for n in nodes if n.name in graph.CONTROL_PATH]
    print(
        f'stack: the control path ({", ".join(path)}) on CPU {control}, the rest of the graph '
        f'and the stack on CPU {_cpus(rest)}',
        flush=True,
    )
    return {control}, rest


def _place_graph(children, placement) -> None:
    """Every thread of every child onto its CPUs again, now that all of them exist (each was
    placed as it started: the threads it made since inherited that)."""
    if placement is None:
        return
    control, rest = placement
    for child in children:
        child.place(control if child.name in graph.CONTROL_PATH else rest)


CPU_CLAIM: list = []  # the lock file of the CPU this stack's control path runs on
OWN_CPUS: list = []  # the stack's own CPUs before the placement

# A busy loop below every other task (SCHED_IDLE: it runs only when nothing else wants the
# CPU), tied to the stack like the nodes.
_KEEP_AWAKE = (
    'import os\n'
    'from robbit_common.supervision import watch_supervisor\n'
    'watch_supervisor()\n'
    'os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))\n'
    'while True:\n'
    '    pass\n'
)


def _keep_awake(args, placement):
    """Lockstep: keep the control path's CPU from idling (None: not needed, or not wanted).

    Each period of the lockstep handshake is a few hand-offs between the sim and the drivers,
    each a thread woken on the control path's CPU. On this VM an idle vCPU halts (no guest
    halt polling), and waking it is a trip through the hypervisor: the same runs went at
    1.04-1.34 x real time on a quiet host and at 1.55-1.75 x beside two busy processes, which
    keep the CPUs from halting. A SCHED_IDLE busy loop on that CPU does the same and takes no
    time the graph wants: 1.68-1.98 x (docs/design.md, "Changes"). It costs the host that
    CPU's idle time for the run; --no-keep-awake lets it idle."""
    if args.pacing != 'lockstep' or args.no_keep_awake or placement is None:
        return None
    from robbit_common.supervision import supervised_env

    proc = subprocess.Popen(
        [sys.executable, '-c', _KEEP_AWAKE],
        env={**os.environ, **supervised_env()},
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    place(proc.pid, placement[0])
    print(
        f'stack: lockstep: CPU {_cpus(placement[0])} kept awake for the handshake (a '
        'SCHED_IDLE busy loop; --no-keep-awake to let it idle)',
        flush=True,
    )
    return proc


def _claim_cpu(cpu: int):
    """An exclusive lock on ``cpu`` for this stack's control path (None: another stack has
    it; the kernel drops the lock when we die)."""
    import fcntl

    path = pathlib.Path(tempfile_dir(), f'robbit-control-cpu-{cpu}.lock')
    try:
        handle = open(path, 'a+')  # noqa: SIM115 - held for the life of the process
    except OSError:
        return None
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        handle.close()
        return None
    return handle


def _cpus(cpus) -> str:
    return ','.join(str(c) for c in sorted(cpus))


def _run_for(duration, monitor, children, stop_requested, died, placement=None):
    """Spin until `duration` s of sim time, a stop or a dead child; the summary (None if the
    clock never moved) and the sim time the run started at. The summary's ``host_steal`` is the
    hypervisor's steal over the run (/proc/stat), beside every realtime figure."""
    wall_start, sim_start = None, None
    cpu_start = None
    next_report = 5.0
    raised = False
    next_graph_check = time.monotonic() + GRAPH_CHECK_PERIOD
    while not stop_requested.is_set():
        monitor.spin_once()
        for child in children:
            if not child.running():
                died.append((child.name, child.proc.returncode))
        if died:
            break
        if time.monotonic() > next_graph_check:
            next_graph_check = time.monotonic() + GRAPH_CHECK_PERIOD
            clocks = monitor.node.count_publishers('/clock')
            if clocks > 1:
                GRAPH_FAULT.append(
                    f'{clocks} /clock publishers in ROS_DOMAIN_ID {_domain()}: another graph '
                    'joined this domain and its clock mixes with ours; the run stops here '
                    '(the bag holds everything up to now)'
                )
                print(f'stack: ERROR: {GRAPH_FAULT[-1]}', flush=True)
                break
        if monitor.sim_time is None:
            continue
        if sim_start is None:
            wall_start, sim_start = time.monotonic(), monitor.sim_time
            cpu_start = cpu_times()
        elapsed = monitor.sim_time - sim_start
        if not raised and elapsed >= graph.PRIORITY_AFTER:
            _place_graph(children, placement)
            _raise_control_path(children, elapsed)
            raised = True
        if elapsed >= next_report:
            hops = len(monitor.events)
            x = monitor.last_state.x if monitor.last_state else math.nan
            rtf = elapsed / max(time.monotonic() - wall_start, 1e-9)
            print(f'stack: t={elapsed:5.1f} s  x={x:6.3f} m  hops={hops:3d}  RTF={rtf:.2f}')
            next_report += 5.0
        if elapsed >= duration:
            break
    if sim_start is None:
        return None, None
    summary = summarize(monitor, monitor.sim_time - sim_start, time.monotonic() - wall_start)
    summary['sim_start'] = sim_start  # [s] the sim time the run's sim_time counts from
    summary['host_steal'] = steal_percent(cpu_start, cpu_times())
    return summary, sim_start


def _collect_health(summary, children, monitor) -> None:
    """The health figures from every node's last /diagnostics report (the final one each
    sent as it went), never from the logs: a run whose logs were lost says the same."""
    monitor.take_reports()
    reports = {c.name: monitor.report(c.name) for c in children}
    nodes = {name: NodeHealth.from_values(values) for name, values in reports.items()}
    summary['health'] = run_health(nodes, graph.NAMESPACE, summary.get('host_steal'))
    # what each node said it published: a bag can be checked against it (fault suite)
    summary['published'] = {name: health.published for name, health in nodes.items()}
    summary['received'] = {name: health.received for name, health in nodes.items()}
    summary['reports'] = reports  # every node's last /diagnostics report, as it sent it


def _print_summary(args, summary, bag, log_dir) -> None:
    summary.update({'bag': str(bag) if bag else None, 'logs': str(log_dir)})
    if GRAPH_FAULT:
        summary['fault'] = GRAPH_FAULT[-1]
    print(format_summary(summary))
    print(format_health(summary['health']))
    if bag:
        print(f'  bag: {bag}')
    if args.summary_json:
        args.summary_json.write_text(json.dumps(summary, indent=2))


def run(args) -> int:
    nodes, commands, bag, log_dir = _plan(args)
    stop_requested = _stop_on_signals()
    GRAPH_FAULT.clear()
    domain_lock = None  # held for the run (the kernel drops it if we are killed)
    try:
        domain_lock = _lock_domain()
        monitor = Monitor()
        try:
            _refuse_shared_domain(monitor, stop_requested)
        except StackError:
            monitor.close()
            raise
    except StackError:
        _remove_if_empty(log_dir)
        if domain_lock is not None:
            domain_lock.close()
        raise
    if args.hardware == 'emulated':
        probe_serial_links(monitor)
    children: list[Child] = []
    died: list[tuple[str, int]] = []
    summary = sim_start = None
    awake = None
    bag_existed = bag is not None and bag.exists()
    try:
        # --hardware emulated keeps every CPU: its EPOS2 link is ~20 hand-offs a cycle between
        # motor_driver's link thread and the emulator, and on the control path's one CPU, at
        # SCHED_FIFO beside the sim, a loaded host held it to 13 cycles/s (fresh-clone make
        # test; 75-92 over two CPUs)
        placement = None if args.hardware == 'emulated' else _claim_placement(nodes)
        awake = _keep_awake(args, placement)
        _start_graph(args, nodes, commands, log_dir, monitor, children, stop_requested, placement)
        print(
            f'stack: graph connected ({len(children)} nodes); running {args.duration:g} s of '
            f'sim time, pacing {args.pacing}' + (f', recording {bag}' if bag else '')
        )
        summary, sim_start = _run_for(
            args.duration, monitor, children, stop_requested, died, placement
        )
    finally:
        if awake is not None:
            awake.kill()
            awake.wait()
        codes = stop_in_order(children, died)
        if summary is not None:
            _collect_health(summary, children, monitor)
        monitor.close()
        if domain_lock is not None:
            domain_lock.close()
        while CPU_CLAIM:
            CPU_CLAIM.pop().close()
        while OWN_CPUS:
            place(os.getpid(), OWN_CPUS.pop())
        if bag is not None and sim_start is None and not bag_existed:
            _discard_unstarted_bag(bag)
    failed = report_exits(children, died, codes, log_dir)
    if summary is not None:
        _print_summary(args, summary, bag, log_dir)
    if GRAPH_FAULT:
        print(f'stack: stopped early: {GRAPH_FAULT[-1]}')
    return 1 if (died or failed or summary is None or GRAPH_FAULT) else 0


def _domain() -> str:
    return os.environ.get('ROS_DOMAIN_ID', '0')


def _way_out(found: str) -> str:
    domain = _domain()
    free = (int(domain) + 1) % 233 if domain.isdigit() else 1  # Fast DDS takes 0..232
    again = ' '.join(['robbit-stack', *sys.argv[1:]])
    return (
        f'ROS_DOMAIN_ID {domain} already has a Robbit graph ({found}): a second one would mix '
        f'both runs. Stop it, or run in a free domain: ROS_DOMAIN_ID={free} {again}'
    )


def _lock_domain():
    """One stack per ROS domain on this host: an exclusive lock file per domain id.

    Certain and instant where DDS discovery is neither (a participant can take a few seconds
    to show up on a loaded host); discovery stays on this host by default, so this is the
    common case. Other graphs (nodes run by hand, a bag played with --clock) are found by
    _refuse_shared_domain. A host where the file cannot be made skips this check."""
    import fcntl

    path = pathlib.Path(tempfile_dir(), f'robbit-stack-domain-{_domain()}.lock')
    try:
        handle = open(path, 'a+')  # noqa: SIM115 - held for the life of the process
    except OSError:
        return None
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        handle.seek(0)
        owner = handle.read().strip() or 'another process'
        handle.close()
        raise StackError(_way_out(f'robbit-stack {owner} runs in it')) from None
    handle.seek(0)
    handle.truncate()
    handle.write(f'pid {os.getpid()}')
    handle.flush()
    return handle


def tempfile_dir() -> str:
    import tempfile

    return tempfile.gettempdir()


def _refuse_shared_domain(monitor, stop_requested) -> None:
    """Listen DOMAIN_LISTEN s for another graph in our ROS domain; StackError if there is one.

    Two graphs in one domain mix their /clock and topics: both runs are wrecked (issue 13).
    Nothing of ours has joined yet, so refusing here leaves the other run untouched.
    """
    end = time.monotonic() + DOMAIN_LISTEN
    while time.monotonic() < end and not stop_requested.is_set():
        monitor.spin_once(0.1)
        found = monitor.other_graph()
        if found:
            raise StackError(
                _way_out('; '.join(found))
                + ' (a node killed just now stays in the graph for up to ~20 s)'
            )


def _remove_if_empty(directory: pathlib.Path) -> None:
    with contextlib.suppress(OSError):
        directory.rmdir()


def _discard_unstarted_bag(bag: pathlib.Path) -> None:
    """A run whose sim clock never moved recorded nothing of a run: its bag (the recorder's
    header and metadata, ~20 KB) would only be mistaken for one. Removed, and said so."""
    try:
        if bag.is_dir():
            import shutil

            shutil.rmtree(bag)
        else:
            bag.unlink()
    except FileNotFoundError:
        return
    print(f'stack: removed {bag}: the run never started')


def main(argv=None):
    if not isinstance(sys.stdout, _SafeStream):
        sys.stdout, sys.stderr = _SafeStream(sys.stdout), _SafeStream(sys.stderr)
    args = parse_args(sys.argv[1:] if argv is None else argv)
    try:
        return run(args)
    except StackError as exc:
        print(f'stack: error: {exc}', file=sys.stderr)
        return 1


if __name__ == '__main__':
    sys.exit(main())
