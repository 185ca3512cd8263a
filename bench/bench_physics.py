"""Benchmark of the robbit_sim physics core: one robot, and a batch of 900 (the paper's Fig 7).

Prints figures, asserts nothing about time. Every figure is also given as a ratio against a
reference loop measured in the same process (a bare `np.add(a, b, out=a)` on arrays of the same
length), so runs on busy or different machines can be compared.

    python bench/bench_physics.py [--n 900] [--sim-time 20] [--measure-time 2] [--profile]

The batch runs the paper's control cycle per robot (torque until impulse_gain·θ̇ reaches the
limit, brake, torque 0 for 0.1 s) over a 30 × 30 grid of torque 0.1-0.3 N·m and impulse limit
0.04-0.07 N·m·s. With --measure-time shorter than --sim-time the 20 s figure is a projection
from the measured stretch (said so in the output).
"""

from __future__ import annotations

import argparse
import cProfile
import io
import pstats
import time

import numpy as np

from robbit_sim.physics import RobotParams, Simulator

TARGET_SINGLE = 600e3  # steps/s
TARGET_BATCH = 10e6  # run·steps/s


def reference_op_time(n: int, reps: int = 20000) -> float:
    """Seconds per bare numpy operation on arrays of length n (best of 3)."""
    a, b = np.zeros(n), np.ones(n)
    best = float('inf')
    for _ in range(3):
        t0 = time.perf_counter()
        for _ in range(reps):
            np.add(a, b, out=a)
        best = min(best, time.perf_counter() - t0)
    return best / reps


def time_steps(sim: Simulator, steps: int, torque, brake) -> float:
    best = float('inf')
    for _ in range(3):
        t0 = time.perf_counter()
        for _ in range(steps):
            sim.step(torque, brake)
        best = min(best, time.perf_counter() - t0)
    return best / steps


def bench_single(params: RobotParams, steps: int) -> float:
    sim = Simulator(params, n=1)
    for _ in range(2000):  # settle into a rocking stance with torque
        sim.step(0.16, False)
    return time_steps(sim, steps, 0.16, False)


def controlled_batch(
    params: RobotParams, n: int, seconds: float
) -> tuple[float, float, Simulator]:
    """Run the control cycle for `seconds` of sim time; returns (wall s, step-only s, sim)."""
    side = round(n**0.5)
    torque_grid = np.linspace(0.1, 0.3, side)
    limit_grid = np.linspace(0.04, 0.07, side)
    torque_set = np.resize(np.repeat(torque_grid, side), n)
    limit = np.resize(np.tile(limit_grid, side), n)
    sim = Simulator(params, n=n)
    gain, hold_off = params.impulse_gain, 0.1
    brake_time = np.full(n, -np.inf)
    braking = np.zeros(n, dtype=bool)
    torque = torque_set.copy()
    steps = round(seconds / params.dt)
    step_only = 0.0
    t0 = time.perf_counter()
    for _ in range(steps):
        t = sim.t
        trigger = ~braking & (gain * sim.omega_rel >= limit)
        brake_time[trigger] = t
        braking = (t - brake_time) < hold_off
        np.multiply(torque_set, ~braking, out=torque)
        s0 = time.perf_counter()
        sim.step(torque, braking)
        step_only += time.perf_counter() - s0
    return time.perf_counter() - t0, step_only, sim


def profile_single(params: RobotParams, steps: int) -> str:
    sim = Simulator(params, n=1)
    prof = cProfile.Profile()
    prof.enable()
    for _ in range(steps):
        sim.step(0.16, False)
    prof.disable()
    out = io.StringIO()
    pstats.Stats(prof, stream=out).sort_stats('tottime').print_stats(12)
    return out.getvalue()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--n', type=int, default=900, help='batch size')
    parser.add_argument('--sim-time', type=float, default=20.0, help='batch sim time [s]')
    parser.add_argument(
        '--measure-time', type=float, default=2.0, help='sim time actually run [s] (projection)'
    )
    parser.add_argument('--single-steps', type=int, default=20000)
    parser.add_argument('--profile', action='store_true', help='cProfile the one-robot step')
    args = parser.parse_args()
    params = RobotParams()

    ref1 = reference_op_time(1)
    step1 = bench_single(params, args.single_steps)
    print('one robot')
    print(f'  step            {step1 * 1e6:8.2f} us  -> {1 / step1 / 1e3:8.1f} k steps/s')
    print(f'  reference op    {ref1 * 1e6:8.2f} us  (np.add on length 1)')
    print(f'  ratio           {step1 / ref1:8.1f} reference ops per step')
    print(
        f'  target          {TARGET_SINGLE / 1e3:8.0f} k steps/s: '
        f'{1 / step1 / TARGET_SINGLE:.3f} of target'
    )

    n = args.n
    refn = reference_op_time(n)
    measured = min(args.measure_time, args.sim_time)
    wall, step_only, sim = controlled_batch(params, n, measured)
    steps = round(measured / params.dt)
    rate = n * steps / wall
    rate_step = n * steps / step_only
    projected = ' (projected)' if measured < args.sim_time else ''
    print(f'batch of {n}, control cycle per robot, {measured:g} s of sim time measured')
    print(
        f'  step + control  {wall / steps * 1e6:8.1f} us/step -> {rate / 1e6:6.2f} M run*steps/s'
    )
    print(
        f'  step only       {step_only / steps * 1e6:8.1f} us/step -> '
        f'{rate_step / 1e6:6.2f} M run*steps/s'
    )
    print(f'  reference op    {refn * 1e6:8.2f} us  (np.add on length {n})')
    print(f'  ratio           {step_only / steps / refn:8.1f} reference ops per step')
    print(
        f'  {args.sim_time:g} s of sim time for {n} robots: '
        f'{wall * args.sim_time / measured:.1f} s wall{projected}'
    )
    print(f'  target          {TARGET_BATCH / 1e6:8.0f} M run*steps/s: {rate / TARGET_BATCH:.2f}')
    info = sim.last
    print(
        f'  at the end: {info.in_contact.mean():.0%} of robots in contact, '
        f'mean x {sim.q[:, 0].mean():.2f} m, solver fallbacks {sim.solver_fallbacks}'
    )
    if args.profile:
        print(profile_single(params, args.single_steps))


if __name__ == '__main__':
    main()
