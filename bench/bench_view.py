"""What the live Foxglove view costs a realtime run: RTF and CPU with and without `--view`.

Runs `robbit-stack --duration D --pacing realtime` twice (without, then with `--view` and a
WebSocket client subscribed to every channel, tests/foxglove_client.py), reads each node's
CPU time from /proc/<pid>/stat just before the stack stops it, and prints the run's RTF, each
node's CPU [% of one core over the run's wall time], and the scene frames per second the
client received. `python bench/bench_view.py [--duration 20] [--state-rate HZ]`.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import os
import pathlib
import re
import socket
import subprocess
import sys
import tempfile
import threading
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / 'tests'))

TICKS = os.sysconf('SC_CLK_TCK')


def cpu_seconds(pid: int) -> float | None:
    try:
        with open(f'/proc/{pid}/stat') as f:
            fields = f.read().rsplit(')', 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / TICKS  # utime + stime


def free_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


async def client_loop(port, stop: threading.Event, result: dict):
    from foxglove_client import FoxgloveClient

    client = await FoxgloveClient().connect(f'ws://127.0.0.1:{port}', timeout=120)
    try:
        n0 = await client.subscribe_all_once_flowing('/robbit/view/scene', 60, 120)
        start = time.monotonic()
        while not stop.is_set():
            try:
                await client.receive_for(0.5)
            except Exception:  # the server went away at the end of the run
                break
        wall = time.monotonic() - start
        result['frames_per_s'] = (len(client.messages['/robbit/view/scene']) - n0) / wall
        result['frames'] = len(client.messages['/robbit/view/scene'])
        result['bytes'] = sum(
            len(d) for d in (m for _, m in client.messages['/robbit/view/scene'])
        )
    finally:
        with contextlib.suppress(Exception):
            await client.close()


def run(duration: float, view: bool, state_rate: float | None, workdir: pathlib.Path):
    from robbit_common.testing import resolve_executable

    name = 'view' if view else 'plain'
    summary = workdir / f'{name}.json'
    cmd = [
        str(resolve_executable('robbit_bringup', 'stack')),
        '--duration', str(duration), '--pacing', 'realtime', '--no-record',
        '--runs-dir', str(workdir), '--name', name, '--summary-json', str(summary),
    ]  # fmt: skip
    if state_rate:
        cmd += ['-p', f'sim_node:state_publish_rate:={state_rate}']
    port = free_port()
    if view:
        cmd += ['--view', '--view-port', str(port)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    pids: dict[str, int] = {}
    cpu: dict[str, float] = {}
    first_cpu: dict[str, float] = {}
    result: dict = {}
    stop = threading.Event()
    thread = None
    if view:
        thread = threading.Thread(
            target=lambda: asyncio.run(client_loop(port, stop, result)), daemon=True
        )
        thread.start()
    started = None
    for line in proc.stdout:
        m = re.search(r'started (\w+) \(pid (\d+)[,)]', line)
        if m:
            pids[m.group(1)] = int(m.group(2))
        if 'graph connected' in line:
            started = time.monotonic()
            first_cpu = {n: cpu_seconds(p) or 0.0 for n, p in pids.items()}
        if line.startswith('stack: t=') or 'run summary' in line:
            # The latest CPU reading before the stack stops the children.
            for n, p in pids.items():
                value = cpu_seconds(p)
                if value is not None:
                    cpu[n] = value
            wall = time.monotonic() - (started or time.monotonic())
        if 'run summary' in line:
            break
    for _ in proc.stdout:
        pass
    proc.wait()
    stop.set()
    if thread is not None:
        thread.join(10)
    data = json.loads(summary.read_text())
    wall = data['wall_time']
    share = {n: 100.0 * (cpu[n] - first_cpu.get(n, 0.0)) / wall for n in cpu}
    return data, share, result


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--duration', type=float, default=20.0)
    parser.add_argument('--state-rate', type=float, help='sim_node state_publish_rate [Hz]')
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        for view in (False, True):
            data, share, result = run(args.duration, view, args.state_rate, pathlib.Path(tmp))
            label = 'with --view' if view else 'without view'
            print(
                f'{label}: {data["sim_time"]:.1f} s sim in {data["wall_time"]:.1f} s wall, '
                f'RTF {data["realtime_factor"]:.2f}, hops {data["hops"]}; '
                f'CPU total {sum(share.values()):.0f} % of one core'
            )
            for n, v in sorted(share.items(), key=lambda kv: -kv[1]):
                print(f'    {n:15s} {v:5.1f} %')
            if view:
                print(
                    f'    viewer received {result.get("frames_per_s", float("nan")):.1f} '
                    f'scene frames/s ({result.get("frames", 0)} frames, '
                    f'{result.get("bytes", 0) / max(result.get("frames", 1), 1):.0f} B each)'
                )


if __name__ == '__main__':
    main()
