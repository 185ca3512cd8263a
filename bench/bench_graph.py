"""Benchmark of the whole graph: `robbit-stack` with the demo config, as a user runs it.

Runs (each a real stack: every node its own process, the recorder and mocap included):
- realtime, `--hardware sim`, --duration s (default 60);
- lockstep twice, --lockstep-duration s each (default 20): its real-time factor, and whether
  the two runs give bit-identical brake stamps;
- realtime, `--hardware emulated` (serial drivers against the EPOS2/Arduino emulators on ptys).

Prints per run: CPU of every process (sampled from /proc over the middle third of the run) and
their total in cores, the real-time factor, delivered/expected messages per stream (what each
node logged it published and received), the trigger's overshoot (brake/events impulse read from
the bag with rosbags, against the run's impulse limit), the sample -> servo command latency
p50/p99 (the sim times each brake command against the feedback sample it answers), the
watchdog / encoder-timeout trips and the recorder's losses. Asserts nothing.

    python bench/bench_graph.py [--duration 60] [--lockstep-duration 20] [--no-emulated]
                                [--max-bag-duration S] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import re
import subprocess
import sys
import tempfile
import time

NS = '/robbit'
_COUNTS = re.compile(r'\]: (published|received): (.*)$')
_LOST_LINE = re.compile(r'\]: lost (\d+) messages')
TRIP_PATTERNS = {
    'watchdog': re.compile(r'\[ERROR\].*watchdog: no torque setpoint'),
    'stale_encoder': re.compile(r'\[ERROR\].*encoder stale'),
    'wall_watchdog': re.compile(r'\[ERROR\].*wall-time watchdog'),
}


class NodeHealth:
    """What one node's log says (its counts as it went, its trips): the bench reads the logs
    (the stack's own summary takes the nodes' /diagnostics reports)."""

    def __init__(self):
        self.published, self.received = {}, {}
        self.trips = dict.fromkeys(TRIP_PATTERNS, 0)
        self.lost = None

    def feed(self, line: str) -> None:
        match = _COUNTS.search(line)
        if match:
            target = self.published if match.group(1) == 'published' else self.received
            for item in match.group(2).split(', '):
                topic, _, number = item.strip().rpartition(' ')
                if topic and number.isdigit():
                    target[topic] = int(number)
            return
        for kind, pattern in TRIP_PATTERNS.items():
            if pattern.search(line):
                self.trips[kind] += 1
                return
        match = _LOST_LINE.search(line)
        if match:
            self.lost = int(match.group(1))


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
_LATENCY = re.compile(r'servo command latency[^:]*: p50 ([\d.]+) ms, p99 ([\d.]+) ms')
_WROTE = re.compile(r'wrote \d+ messages to \S+: (.*)$')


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


def run_stack(label: str, args: list[str], duration: float, workdir: pathlib.Path) -> dict:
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
    with open(log_path, 'w') as log:
        proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT)
        # sample the middle third of the run (start-up takes a few seconds of wall time)
        time.sleep(5.0 + duration / 3.0)
        pids = [proc.pid, *descendants(proc.pid)]
        hz = os.sysconf('SC_CLK_TCK')
        a, t0 = cpu_ticks(pids), time.monotonic()
        time.sleep(max(2.0, duration / 3.0))
        b, t1 = cpu_ticks(pids), time.monotonic()
        proc.wait()
    wall = time.monotonic() - start
    cpu = {k: (b[k] - a.get(k, 0)) / hz / (t1 - t0) for k in b}
    out = {'label': label, 'exit': proc.returncode, 'wall': wall, 'cpu': cpu}
    out['cpu_total'] = sum(cpu.values())
    try:
        out['summary'] = json.loads(summary_path.read_text())
    except (OSError, ValueError):
        out['summary'] = {}
    logs = workdir / f'{name}.logs'
    health = {}
    latency = None
    bag_counts: dict[str, int] = {}
    for path in sorted(logs.glob('*.log')):
        node = path.stem
        h = NodeHealth()
        for line in path.read_text(errors='replace').splitlines():
            h.feed(line)
            match = _LATENCY.search(line)
            if match and node == 'sim_node':
                latency = (float(match.group(1)), float(match.group(2)))
            match = _WROTE.search(line)
            if match and node == 'recorder':
                for item in match.group(1).split(', '):
                    topic, _, n = item.rpartition(' ')
                    if n.isdigit():
                        bag_counts[topic] = int(n)
        health[node] = h
    out['latency_ms'] = latency
    out['trips'] = {
        kind: sum(h.trips[kind] for h in health.values()) for kind in ('watchdog', 'stale_encoder')
    }
    out['recorder_lost'] = health['recorder'].lost if 'recorder' in health else None
    streams = []
    for topic, publisher, receivers in STREAMS:
        full = qualify(topic)
        sent = health.get(publisher, NodeHealth()).published.get(full)
        row = {'topic': topic, 'sent': sent, 'received': {}}
        for node in receivers:
            if node == 'recorder':
                row['received'][node] = bag_counts.get(full)
            elif node in health:
                row['received'][node] = health[node].received.get(full)
        streams.append(row)
    out['streams'] = streams
    bag = pathlib.Path(out['summary'].get('bag') or workdir / f'{name}.mcap')
    out['overshoot'], out['brake_stamps'] = trigger_figures(bag)
    out['cycle_rate'] = cycle_rate(bag) if bag.exists() else None
    return out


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
    limit = run_impulse_limit(bag)
    if not impulses or limit is None:
        return None, stamps
    over = np.asarray(impulses) / limit - 1.0
    return (float(np.median(over)), float(over.max())), stamps


def run_impulse_limit(bag: pathlib.Path) -> float | None:
    """brake_trigger's impulse_limit from the bag's robbit metadata (the run's parameter file)."""
    from mcap.reader import make_reader

    from robbit_bag.layout import bag_files

    with open(bag_files(bag)[0], 'rb') as handle:
        for record in make_reader(handle).iter_metadata():
            if record.name == 'robbit':
                params = json.loads(record.metadata.get('parameters', '{}'))
                section = params.get('/robbit/brake_trigger', {}).get('ros__parameters', {})
                return section.get('impulse_limit')
    return None


def print_run(r: dict) -> None:
    s = r['summary']
    print(
        f'\n=== {r["label"]}: exit {r["exit"]}, {s.get("sim_time", 0):.1f} s sim in '
        f'{s.get("wall_time", 0):.1f} s, real-time factor {s.get("realtime_factor", 0):.3f}'
    )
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
    if r['latency_ms']:
        print(
            f'  sample -> servo command latency: p50 {r["latency_ms"][0]:.2f} ms, '
            f'p99 {r["latency_ms"][1]:.2f} ms'
        )
    print(
        f'  trips: watchdog {r["trips"]["watchdog"]}, encoder timeout '
        f'{r["trips"]["stale_encoder"]}; recorder lost {r["recorder_lost"]} messages'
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


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--duration', type=float, default=60.0)
    parser.add_argument('--lockstep-duration', type=float, default=20.0)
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
    print(f'graph benchmark: demo config, load average before {os.getloadavg()[0]:.2f}')
    results = []
    with tempfile.TemporaryDirectory(prefix='robbit-bench-graph-') as tmp:
        work = pathlib.Path(tmp)
        results.append(run_stack('realtime sim', [], args.duration, work))
        print_run(results[-1])
        if args.max_bag_duration > 0:
            split = ['--max-bag-duration', f'{args.max_bag_duration:g}']
            results.append(run_stack('realtime sim split', split, args.duration, work))
            print_run(results[-1])
        if not args.no_lockstep:
            a = run_stack('lockstep a', ['--pacing', 'lockstep'], args.lockstep_duration, work)
            print_run(a)
            b = run_stack('lockstep b', ['--pacing', 'lockstep'], args.lockstep_duration, work)
            print_run(b)
            # the runs stop a few periods apart: compare the brakes of the common duration
            end = args.lockstep_duration * 1e9 - 0.5e9
            stamps_a = [t for t in a['brake_stamps'] if t < end]
            stamps_b = [t for t in b['brake_stamps'] if t < end]
            same = stamps_a == stamps_b and bool(stamps_a)
            print(
                f'\n  lockstep: {len(stamps_a)} and {len(stamps_b)} brakes before '
                f'{end * 1e-9:g} s, stamps bit-identical: {same}'
            )
            results += [a, b]
        if not args.no_emulated:
            alone = link_alone()
            results.append(
                run_stack('realtime emulated', ['--hardware', 'emulated'], args.duration, work)
            )
            results[-1]['link_alone'] = alone
            print_run(results[-1])
    print(f'\nload average after {os.getloadavg()[0]:.2f}')
    if args.json:
        args.json.write_text(json.dumps(results, indent=2, default=str))
    return 0


if __name__ == '__main__':
    sys.exit(main())
