"""A CPU's descheduling, reproduced: the hypervisor's steal on this host, on demand.

A virtual host's vCPU is taken away for tens of ms at a time (the `steal` column of
/proc/stat; 1-11 % of the CPU time on the development VM within one hour): whatever runs on
it freezes, the other vCPU runs on. This process does the same to one CPU: a SCHED_FIFO busy
loop above every other task (priority 80; the control path runs at 10) pinned to one CPU for
20-80 ms at random times, the rest asleep, sized so that the stalls take ``percent`` % of one
CPU's time. Each stall picks a CPU at random (``--cpu`` fixes it). Needs the right to
SCHED_FIFO (root, CAP_SYS_NICE or an rtprio limit); without it, exit 3 with one line.

A busy loop alone is no descheduled vCPU: the kernel sees the CPU taken and moves what it can
elsewhere (the real-time scheduler pushes a preempted SCHED_FIFO task to a free CPU at once,
the fair scheduler's balancing soon after), where a descheduled vCPU's tasks wait for it, the
guest not knowing. So with ``--tree PID`` every thread of PID and its descendants that last
ran on the stalled CPU is held there for the stall (its affinity set to that CPU, put back
after): what ran on the vCPU freezes, what ran on the other goes on.

    python tests/steal_hog.py --percent 10 --seconds 30 [--tree PID] [--cpu 1] [--seed 7]

Prints one JSON line at the end: stalls, total stalled time, the share of one CPU, per CPU.
Used by the fault class `steal` (tests/robbit_faults.py, `make faults`) and the graph bench.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import random
import signal
import sys
import time

PRIORITY = 80  # above the control path's SCHED_FIFO 10 (robbit_bringup.graph)
STALL_MIN, STALL_MAX = 0.020, 0.080  # [s]


def tree_threads(root: int) -> list[int]:
    """Every thread of process ``root`` and of its descendants."""
    threads, frontier = [], [root]
    while frontier:
        pid = frontier.pop()
        try:
            tids = [int(t) for t in os.listdir(f'/proc/{pid}/task')]
        except OSError:
            continue
        threads += tids
        for tid in tids:
            try:
                with open(f'/proc/{pid}/task/{tid}/children') as children:
                    frontier += [int(c) for c in children.read().split()]
            except OSError:
                pass
    return threads


def last_cpu(tid: int) -> int | None:
    """The CPU a thread last ran on (/proc stat field 39), None once it is gone."""
    try:
        with open(f'/proc/{tid}/stat') as stat:
            return int(stat.read().rsplit(')', 1)[1].split()[36])
    except (OSError, IndexError, ValueError):
        return None


def hold(tree: int | None, cpu: int) -> dict[int, set]:
    """Pin every thread of the tree that last ran on ``cpu`` to it; their old affinities."""
    held = {}
    if tree is None:
        return held
    for tid in tree_threads(tree):
        if last_cpu(tid) != cpu:
            continue
        try:
            held[tid] = os.sched_getaffinity(tid)
            os.sched_setaffinity(tid, {cpu})
        except OSError:
            held.pop(tid, None)
    return held


def release(held: dict[int, set]) -> None:
    for tid, cpus in held.items():
        with contextlib.suppress(OSError):  # gone meanwhile
            os.sched_setaffinity(tid, cpus)


def hog(
    percent: float,
    seconds: float,
    cpus=None,
    seed=None,
    low=STALL_MIN,
    high=STALL_MAX,
    tree: int | None = None,
):
    """Stall random CPUs (of ``cpus``) for ``seconds``, holding ``tree``'s threads that ran on
    the stalled CPU there; returns what was done."""
    if not 0.0 < percent < 100.0:
        raise ValueError(f'percent must be in (0, 100): {percent}')
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(PRIORITY))
    rng = random.Random(seed)
    cpus = sorted(cpus or os.sched_getaffinity(0))
    start = time.monotonic()
    end = start + seconds
    stalls: list[tuple[int, float]] = []
    frozen: list[int] = []  # threads of the tree held on the stalled CPU, per stall
    while True:
        stall = rng.uniform(low, high)
        # the time between two stalls, so that on average stall / (stall + gap) = percent
        time.sleep(stall * (100.0 / percent - 1.0) * rng.uniform(0.5, 1.5))
        if time.monotonic() + stall > end:
            break
        cpu = rng.choice(cpus)
        held = hold(tree, cpu)
        try:
            os.sched_setaffinity(0, {cpu})
            began = time.monotonic()
            while time.monotonic() - began < stall:
                pass
        finally:
            release(held)
        stalls.append((cpu, time.monotonic() - began))
        frozen.append(len(held))
    wall = time.monotonic() - start
    per_cpu = {cpu: round(sum(d for c, d in stalls if c == cpu) * 1e3, 1) for cpu in cpus}
    return {
        'stalls': len(stalls),
        'stalled_ms': round(sum(d for _, d in stalls) * 1e3, 1),
        'percent_of_one_cpu': round(100.0 * sum(d for _, d in stalls) / wall, 2),
        'longest_ms': round(max((d for _, d in stalls), default=0.0) * 1e3, 1),
        'per_cpu_ms': per_cpu,
        'seconds': round(wall, 2),
        'threads_held_per_stall': round(sum(frozen) / len(frozen), 1) if frozen else 0,
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--percent', type=float, default=10.0, help='% of one CPU (10)')
    parser.add_argument('--seconds', type=float, default=30.0)
    parser.add_argument('--cpu', type=int, action='append', help='stall only this CPU')
    parser.add_argument('--seed', type=int)
    parser.add_argument('--tree', type=int, metavar='PID', help='hold its threads on the CPU')
    args = parser.parse_args(argv)
    signal.signal(signal.SIGTERM, signal.default_int_handler)  # the held threads go back
    try:
        report = hog(args.percent, args.seconds, args.cpu, args.seed, tree=args.tree)
    except PermissionError:
        print('steal_hog: no right to SCHED_FIFO here (root, CAP_SYS_NICE or an rtprio limit)')
        return 3
    except (ValueError, OSError) as error:
        print(f'steal_hog: {error}')
        return 2
    except KeyboardInterrupt:
        return 1
    print(json.dumps(report), flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
