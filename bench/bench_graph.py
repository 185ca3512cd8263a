"""Benchmark of the whole graph: `robbit-stack` with the demo config, as a user runs it.

Runs (each a real stack: every node its own process, the recorder and mocap included):
- realtime, `--hardware sim`, --duration s (default 60);
- lockstep --lockstep-runs times (default 2), --lockstep-duration s each (default 20): its
  real-time factor, and whether the runs give bit-identical brake stamps;
- realtime, `--hardware emulated` (serial drivers against the EPOS2/Arduino emulators on ptys),
  --emulated-runs times, each after the paced link alone (its reference);
- realtime with a CPU's descheduling injected (tests/steal_hog.py: a SCHED_FIFO hog on one CPU
  for 20-80 ms at random times, --steal % of one CPU, the graph's threads on that CPU held
  there), --steal-runs times of --steal-duration s: the issue-22 target (0 trips, impulse at
  the lock within 3 %, RTF >= 0.97). Skipped with the reason without the right to SCHED_FIFO;
- with --max-bag-duration S, realtime once more with the recorder splitting the bag every S s
  (a bag directory, issue 23): the graph's health and the recorder's CPU with splitting on.

Prints per run: the host's steal during it (/proc/stat, the hypervisor's), CPU of every process
(sampled from /proc over the middle third of the run) and their total in cores, the real-time
factor, delivered/sent messages per stream (what each node reported on /diagnostics, the run
summary's counters, never its logs), the trigger's overshoot (brake/events impulse read from
the bag with rosbags, against the run's impulse limit), the impulse at the lock (sim truth,
sim/state), the sample -> servo command latency p50/p99 (the sim times each brake command
against the feedback sample it answers), the largest scheduling gap of each control-path
process, the sim's slips, the watchdog / encoder-timeout trips and the recorder's losses; then
a table of every run. Asserts nothing.

    python bench/bench_graph.py [--duration 60] [--lockstep-duration 20] [--lockstep-runs 2]
        [--emulated-runs 1] [--steal 10] [--steal-runs 1] [--steal-duration 30]
        [--only realtime,lockstep,emulated,steal] [--max-bag-duration S] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import pathlib
import re
import subprocess
import sys
import tempfile
import time

from robbit_bringup.health import cpu_times, steal_percent

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / 'tests'))
import robbit_faults as faults  # the steal hog, the lock impulses, the limit (tests/)

NS = '/robbit'
# (stream, publishing node, [(receiving node, how it counts: 'received' or 'bag')])
STREAMS = (
    ('hw/motor/feedback', 'sim_node', ('motor_driver', 'recorder')),
    ('encoder', 'motor_driver', ('brake_trigger', 'recorder')),
    ('motor/torque_setpoint', 'brake_trigger', ('motor_driver', 'recorder')),
    ('hw/motor/command', 'motor_driver', ('sim_node', 'recorder')),
    ('hw/servo/command', 'brake_trigger', ('sim_node', 'recorder')),
    ('sim/state', 'sim_node', ('mocap_node', 'recorder')),
    ('mocap/pose', 'mocap_node', ('gait_metrics', 'recorder')),
    ('/clock', 'sim_node', ('motor_driver', 'brake_trigger', 'recorder')),
)


def qualify(topic: str) -> str:
    return topic if topic.startswith('/') else f'{NS}/{topic}'


def descendants(pid: int) -> list[int]:
    out, frontier = [], [pid]
    while frontier:
        nxt = []
        for p in frontier:
            try:
                children = pathlib.Path(f'/proc/{p}/task/{p}/children').read_text().split()
            except OSError:
                children = []
            nxt += [int(c) for c in children]
        out += nxt
        frontier = nxt
    return out


def process_name(pid: int) -> str | None:
    try:
        cmd = pathlib.Path(f'/proc/{pid}/cmdline').read_bytes().split(b'\0')
    except OSError:
        return None
    text = ' '.join(c.decode(errors='replace') for c in cmd)
    match = re.search(r'__node:=(\w+)', text)
    if match:
        return match.group(1)
    if 'stack' in text:
        return 'stack (monitor)'
    return None


def cpu_ticks(pids) -> dict[str, int]:
    ticks: dict[str, int] = {}
    for pid in pids:
        name = process_name(pid)
        try:
            fields = pathlib.Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
        except OSError:
            continue
        if name:
            ticks[name] = ticks.get(name, 0) + int(fields[11]) + int(fields[12])
    return ticks


def run_stack(
    label: str, args: list[str], duration: float, workdir: pathlib.Path, steal: float = 0.0
) -> dict:
    name = label.replace(' ', '_')
    summary_path = workdir / f'{name}.json'
    cmd = [
        'robbit-stack',
        '--duration',
        str(duration),
        '--name',
        name,
        '--runs-dir',
        str(workdir),
        '--summary-json',
        str(summary_path),
        *args,
    ]
    log_path = workdir / f'{name}.stack.log'
    start = time.monotonic()
    before = cpu_times()
    hog = None
    with open(log_path, 'w') as log:
        proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT)
        while 'graph connected' not in log_path.read_text() and proc.poll() is None:
            time.sleep(0.1)
        if steal:
            hog = faults.steal_hog(steal, duration, proc.pid)
        # sample the middle third of the run's wall time: lockstep runs faster than real
        # time (~2x), so its third is shorter
        third = duration / 3.0 / (2.5 if '--pacing' in args and 'lockstep' in args else 1.0)
        time.sleep(third)
        pids = [proc.pid, *descendants(proc.pid)]
        hz = os.sysconf('SC_CLK_TCK')
        a, t0 = cpu_ticks(pids), time.monotonic()
        time.sleep(max(1.0, third))
        b, t1 = cpu_ticks(pids), time.monotonic()
        proc.wait()
    wall = time.monotonic() - start
    cpu = {k: (b[k] - a.get(k, 0)) / hz / (t1 - t0) for k in b}
    out = {'label': label, 'exit': proc.returncode, 'wall': wall, 'cpu': cpu}
    out['host_steal'] = steal_percent(before, cpu_times())
    out['cpu_total'] = sum(cpu.values())
    if hog is not None:
        hog_out, _ = hog.communicate(timeout=duration + 30)
        try:
            out['hog'] = json.loads(hog_out.strip().splitlines()[-1])
        except (ValueError, IndexError):
            out['hog'] = {'error': hog_out.strip()[-300:]}
    try:
        out['summary'] = json.loads(summary_path.read_text())
    except (OSError, ValueError):
        out['summary'] = {}
    summary = out['summary']
    health = summary.get('health', {})
    reports = summary.get('reports', {})
    # every figure from the counters the nodes reported on /diagnostics (the summary's)
    sim = reports.get('sim_node', {})
    p50, p99 = sim.get('servo latency p50 [ms]'), sim.get('servo latency p99 [ms]')
    out['latency_ms'] = (p50, p99) if p50 is not None else None
    out['trips'] = {
        'watchdog': health.get('watchdog_trips'),
        'stale_encoder': health.get('stale_encoder_trips'),
        'wall_watchdog': health.get('wall_watchdog_trips'),
    }
    out['recorder_lost'] = health.get('recorder_lost')
    out['gaps'] = health.get('sched_gap_max_ms') or {}
    out['slips'] = (health.get('slips'), health.get('slipped_ms'))
    published, received = summary.get('published', {}), summary.get('received', {})
    wrote = {
        key.split(' ', 1)[1]: n
        for key, n in reports.get('recorder', {}).items()
        if key.startswith('wrote ')
    }
    streams = []
    for topic, publisher, receivers in STREAMS:
        full = qualify(topic)
        sent = published.get(publisher, {}).get(full)
        row = {'topic': topic, 'sent': sent, 'received': {}}
        for node in receivers:
            if node == 'recorder':
                row['received'][node] = wrote.get(full)
            elif node in received:
                row['received'][node] = received[node].get(full)
        streams.append(row)
    out['streams'] = streams
    bag = pathlib.Path(summary.get('bag') or workdir / f'{name}.mcap')
    out['overshoot'], out['brake_stamps'] = trigger_figures(bag)
    out['lock'] = lock_figures(bag)
    out['cycle_rate'] = cycle_rate(bag) if bag.exists() else None
    return out


def lock_figures(bag: pathlib.Path):
    """(min, max) of the impulse at the lock / the limit - 1 (sim truth, after two hops)."""
    if not bag.exists():  # a file, or a bag directory (a split recording)
        return None
    limit = faults.impulse_limit(bag)
    locks = faults.lock_impulses(bag)[2:]
    if not limit or not locks:
        return None
    return min(locks) / limit - 1.0, max(locks) / limit - 1.0


def cycle_rate(bag: pathlib.Path) -> float | None:
    """Median motor/state cycle_rate over the second half of the bag (EPOS2 cycles/s)."""
    from rosbags.highlevel import AnyReader

    rates = []
    with AnyReader([bag]) as reader:
        connections = [c for c in reader.connections if c.topic.endswith('motor/state')]
        for connection, _, raw in reader.messages(connections=connections):
            rates.append(reader.deserialize(raw, connection.msgtype).cycle_rate)
    rates = [r for r in rates[len(rates) // 2 :] if r > 0]
    return sorted(rates)[len(rates) // 2] if rates else None


def trigger_figures(bag: pathlib.Path):
    """(median, max) of impulse/limit - 1 over brake/events, and the brake stamps [ns]."""
    try:
        from rosbags.highlevel import AnyReader
    except ImportError:
        return None, []
    import numpy as np

    if not bag.exists():  # a file, or a bag directory (a split recording)
        return None, []
    impulses, stamps, limit = [], [], None
    with AnyReader([bag]) as reader:
        connections = [c for c in reader.connections if c.topic.endswith('brake/events')]
        for connection, _, raw in reader.messages(connections=connections):
            msg = reader.deserialize(raw, connection.msgtype)
            impulses.append(msg.impulse)
            stamps.append(msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec)
    limit = faults.impulse_limit(bag)
    if not impulses or limit is None:
        return None, stamps
    over = np.asarray(impulses) / limit - 1.0
    return (float(np.median(over)), float(over.max())), stamps


def _percent(value) -> str:
    return '-' if value is None else f'{value:.1f} %'


def print_run(r: dict) -> None:
    s = r['summary']
    print(
        f'\n=== {r["label"]}: exit {r["exit"]}, {s.get("sim_time", 0):.1f} s sim in '
        f'{s.get("wall_time", 0):.1f} s, real-time factor {s.get("realtime_factor", 0):.3f}, '
        f'host steal {_percent(r.get("host_steal"))}'
    )
    if r.get('hog'):
        print(f'  injected: {r["hog"]}')
    print(
        '  CPU [cores]: '
        + ', '.join(f'{k} {v:.2f}' for k, v in sorted(r['cpu'].items(), key=lambda kv: -kv[1]))
    )
    print(f'  CPU total: {r["cpu_total"]:.2f} cores (of 2)')
    print('  messages delivered / sent per stream:')
    for row in r['streams']:
        sent = row['sent']
        parts = []
        for node, n in row['received'].items():
            if n is None or not sent:
                parts.append(f'{node} -')
            else:
                parts.append(f'{node} {n}/{sent} ({100.0 * n / sent:.2f} %)')
        print(f'    {row["topic"]:22s} sent {sent}: ' + ', '.join(parts))
    if r['overshoot']:
        print(
            f'  overshoot (estimate/limit - 1): median {100 * r["overshoot"][0]:+.2f} %,'
            f' max {100 * r["overshoot"][1]:+.2f} % over {len(r["brake_stamps"])} brakes'
        )
    if r.get('lock'):
        print(
            f'  impulse at the lock (sim truth) / limit - 1: {100 * r["lock"][0]:+.2f} % .. '
            f'{100 * r["lock"][1]:+.2f} %'
        )
    if r['latency_ms']:
        print(
            f'  sample -> servo command latency: p50 {r["latency_ms"][0]:.2f} ms, '
            f'p99 {r["latency_ms"][1]:.2f} ms'
        )
    if r['gaps']:
        print(
            '  largest scheduling gap: '
            + ', '.join(f'{k} {v:.1f} ms' for k, v in sorted(r['gaps'].items()))
            + f'; sim slips {r["slips"][0]} ({r["slips"][1] or 0:.0f} ms)'
        )
    print(
        f'  trips: watchdog {r["trips"]["watchdog"]}, encoder timeout '
        f'{r["trips"]["stale_encoder"]}, wall-time {r["trips"]["wall_watchdog"]}; recorder lost '
        f'{r["recorder_lost"]} messages'
    )
    if r['cycle_rate']:
        alone = r.get('link_alone')
        reference = (
            f'; the paced link alone (bench_serial, just before): {alone:.1f} Hz, '
            f'{r["cycle_rate"] / alone:.3f} x'
            if alone
            else ''
        )
        print(
            f'  transport cycles/s in motor_driver (median): {r["cycle_rate"]:.1f} Hz{reference}'
        )


def link_alone(seconds: float = 5.0) -> float:
    """Cycles/s of the EPOS2 driver against the emulator pacing its answers at 115200 8N1, in
    this process with nothing else running: the reference of the emulated run."""
    from bench_serial import run

    return run(seconds, 'rs232_v1', True, 0.0005)['cycles_per_s']


RUN_KINDS = ('realtime', 'lockstep', 'emulated', 'steal')


def table(results: list[dict]) -> str:
    """One line per run: what a reader compares across runs and benches."""
    head = f'{"run":24s} {"steal":>6s} {"RTF":>6s} {"trips":>5s} {"lock impulse":>16s}'
    head += f' {"cycles/s":>9s}'
    lines = [head, '-' * len(head)]
    for r in results:
        trips = sum(v or 0 for v in r['trips'].values())
        lock = r.get('lock')
        lock_text = f'{100 * lock[0]:+.1f}..{100 * lock[1]:+.1f} %' if lock else '-'
        rate = r.get('cycle_rate')
        rate_text = '-' if not rate or rate > 500 else f'{rate:.1f}'
        steal = r.get('host_steal')
        lines.append(
            f'{r["label"]:24s} {_percent(steal):>6s} '
            f'{r["summary"].get("realtime_factor", math.nan):6.3f} {trips:5d} {lock_text:>16s} '
            f'{rate_text:>9s}'
        )
    return '\n'.join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--duration', type=float, default=60.0)
    parser.add_argument('--lockstep-duration', type=float, default=20.0)
    parser.add_argument('--lockstep-runs', type=int, default=2)
    parser.add_argument('--emulated-runs', type=int, default=1)
    parser.add_argument('--steal', type=float, default=10.0, help='%% of one CPU (10)')
    parser.add_argument('--steal-runs', type=int, default=1)
    parser.add_argument('--steal-duration', type=float, default=30.0)
    parser.add_argument('--only', default=','.join(RUN_KINDS), help='runs to do (all)')
    parser.add_argument('--no-emulated', action='store_true')
    parser.add_argument('--no-lockstep', action='store_true')
    parser.add_argument(
        '--max-bag-duration',
        type=float,
        default=0.0,
        metavar='S',
        help='also run realtime with the recorder splitting every S s (issue 23)',
    )
    parser.add_argument('--json', type=pathlib.Path)
    args = parser.parse_args(argv)
    kinds = set(args.only.split(','))
    if not kinds <= set(RUN_KINDS):
        parser.error(f'--only: one or more of {",".join(RUN_KINDS)}')
    kinds -= {'emulated'} if args.no_emulated else set()
    kinds -= {'lockstep'} if args.no_lockstep else set()
    print(f'graph benchmark: demo config, load average before {os.getloadavg()[0]:.2f}')
    results = []
    with tempfile.TemporaryDirectory(prefix='robbit-bench-graph-') as tmp:
        work = pathlib.Path(tmp)
        if 'realtime' in kinds:
            results.append(run_stack('realtime sim', [], args.duration, work))
            print_run(results[-1])
            if args.max_bag_duration > 0:
                split = ['--max-bag-duration', f'{args.max_bag_duration:g}']
                results.append(run_stack('realtime sim split', split, args.duration, work))
                print_run(results[-1])
        if 'lockstep' in kinds:
            runs = []
            for index in range(args.lockstep_runs):
                label = f'lockstep {chr(ord("a") + index) if index < 26 else index}'
                runs.append(
                    run_stack(label, ['--pacing', 'lockstep'], args.lockstep_duration, work)
                )
                print_run(runs[-1])
            # the runs stop a few periods apart: compare the brakes of the common duration
            end = args.lockstep_duration * 1e9 - 0.5e9
            stamps = [[t for t in r['brake_stamps'] if t < end] for r in runs]
            same = bool(stamps and stamps[0]) and all(s == stamps[0] for s in stamps)
            factors = ', '.join(
                f'{r["summary"].get("realtime_factor", math.nan):.2f}' for r in runs
            )
            print(
                f'\n  lockstep: {len(runs)} runs at {factors} x real time; '
                f'{[len(s) for s in stamps]} brakes before {end * 1e-9:g} s, stamps '
                f'bit-identical: {same}'
            )
            results += runs
        if 'emulated' in kinds:
            for index in range(args.emulated_runs):
                alone = link_alone()
                label = 'realtime emulated' + (f' {index + 1}' if args.emulated_runs > 1 else '')
                results.append(run_stack(label, ['--hardware', 'emulated'], args.duration, work))
                results[-1]['link_alone'] = alone
                print_run(results[-1])
        if 'steal' in kinds:
            why = faults.can_steal()
            if why:
                print(f'\n=== steal runs skipped: {why}')
            for index in range(args.steal_runs if not why else 0):
                label = f'steal {args.steal:g} % {index + 1}'
                results.append(run_stack(label, [], args.steal_duration, work, args.steal))
                print_run(results[-1])
    print('\n' + table(results))
    print(f'\nload average after {os.getloadavg()[0]:.2f}')
    if args.json:
        args.json.write_text(json.dumps(results, indent=2, default=str))
    return 0


if __name__ == '__main__':
    sys.exit(main())
