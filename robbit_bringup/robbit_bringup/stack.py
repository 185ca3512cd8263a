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
import sys
import time

from ament_index_python.packages import get_package_share_directory
import yaml

from robbit_bringup import graph
from robbit_bringup.health import format_health, run_health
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


def _plan(args):
    """Everything decided before a process starts: config, names, bag, per-node commands."""
    config = args.config or default_config()
    if not pathlib.Path(config).is_file():
        raise StackError(f'parameter file {config} does not exist')
    from robbit_common.params import StartupError, check_params_file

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
        # the bag records what the nodes ran with: the file plus pacing and -p overrides
        effective = log_dir / 'parameters.yaml'
        with open(config) as f:
            base = yaml.safe_load(f) or {}
        overrides.setdefault('recorder', [])[:0] = [
            ('output', str(bag)),
            ('run_parameters', str(effective.resolve())),
        ]
        effective.write_text(
            yaml.safe_dump(graph.effective_parameters(base, nodes, overrides), sort_keys=False)
        )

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

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    return stop_requested


def _start_graph(args, nodes, commands, log_dir, monitor, children, stop_requested) -> None:
    """Everything but the sim, then the sim once they are matched; returns with the clock up."""
    # realtime: the sample -> brake path first when the host is busy. Not in lockstep: there
    # the graph runs flat out and a recorder of lower priority would fall behind.
    priority = args.pacing == 'realtime'
    sim = nodes[-1]
    # Everything but the sim first: when the clock starts, every subscriber is matched.
    for spec in nodes[:-1]:
        children.append(
            Child(spec, commands[spec.name], log_dir / f'{spec.name}.log', args.verbose, priority)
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
    children.append(Child(sim, sim_command, log_dir / f'{sim.name}.log', args.verbose, priority))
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


def _run_for(duration, monitor, children, stop_requested, died):
    """Spin until `duration` s of sim time, a stop or a dead child; the summary (None if the
    clock never moved) and the sim time the run started at."""
    wall_start, sim_start = None, None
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
        elapsed = monitor.sim_time - sim_start
        if not raised and elapsed >= graph.PRIORITY_AFTER:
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
    return summarize(
        monitor, monitor.sim_time - sim_start, time.monotonic() - wall_start
    ), sim_start


def _print_summary(args, summary, children, bag, log_dir) -> None:
    summary.update({'bag': str(bag) if bag else None, 'logs': str(log_dir)})
    summary['health'] = run_health({c.name: c.health for c in children}, graph.NAMESPACE)
    # what each node said it published: a bag can be checked against it (fault suite)
    summary['published'] = {c.name: c.health.published for c in children}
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
    bag_existed = bag is not None and bag.exists()
    try:
        _start_graph(args, nodes, commands, log_dir, monitor, children, stop_requested)
        print(
            f'stack: graph connected ({len(children)} nodes); running {args.duration:g} s of '
            f'sim time, pacing {args.pacing}' + (f', recording {bag}' if bag else '')
        )
        summary, sim_start = _run_for(args.duration, monitor, children, stop_requested, died)
    finally:
        codes = stop_in_order(children, died)
        monitor.close()
        if domain_lock is not None:
            domain_lock.close()
        if bag is not None and sim_start is None and not bag_existed:
            _discard_unstarted_bag(bag)
    failed = report_exits(children, died, codes, log_dir)
    if summary is not None:
        _print_summary(args, summary, children, bag, log_dir)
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
        bag.unlink()
    except FileNotFoundError:
        return
    print(f'stack: removed {bag}: the run never started')


def main(argv=None):
    args = parse_args(sys.argv[1:] if argv is None else argv)
    try:
        return run(args)
    except StackError as exc:
        print(f'stack: error: {exc}', file=sys.stderr)
        return 1


if __name__ == '__main__':
    sys.exit(main())
