"""Benchmark of the robbit_sim physics core, compiled (numba) and numpy, beside MuJoCo.

Prints figures, asserts nothing about time. Measured in the same run:

- one robot: the numpy reference `Simulator.step`, the compiled `Simulator.run` (many steps per
  call, constant torque: the rocking stance), the same with the ellipse foot (ELLIPSE), and
  the compiled sweep chunk with the MSI cycle;
- a batch of 900 with the MSI control cycle (the paper's Fig 7 grid, 30 × 30 over torque
  0.1-0.3 N·m and impulse limit 0.04-0.07 N·m·s), compiled on 1 and on 2 threads, and the
  numpy reference (Simulator + MsiCycle, a short stretch, projected);
- MuJoCo on the equivalent MJCF model bench/robbit_mujoco.xml (soft contact, see the file):
  mj_step called from Python, its C loop (rollout of one robot) and a rollout of 64;
- process start of the compiled path: a fresh interpreter with an empty numba cache (cold:
  compilation) and again with the cache filled (warm).

    python bench/bench_physics.py [--sim-time 20] [--single-steps 5000000] [--no-mujoco]
"""

from __future__ import annotations

import argparse
from concurrent.futures import ThreadPoolExecutor
import os
from pathlib import Path
import subprocess
import sys
import tempfile
import time

import numpy as np

from robbit_sim.physics import RobotParams, Simulator, compiled

HERE = Path(__file__).resolve().parent
MJCF = HERE / 'robbit_mujoco.xml'
TORQUE = 0.16  # N·m, the one-robot load (rocking stance)
ELLIPSE = 'ellipse:0.24:0.18'  # foot of the ellipse figure (the disc is the default)


def best_of(fn, repeats=3):
    best = float('inf')
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def grid(n):
    side = round(n**0.5)
    torque = np.resize(np.repeat(np.linspace(0.1, 0.3, side), side), n)
    limit = np.resize(np.tile(np.linspace(0.04, 0.07, side), side), n)
    return torque, limit


def msi_run(params, torque, limit, seconds):
    """Compiled chunk from rest with the MSI cycle; returns the Simulator."""
    sim = Simulator(params, torque.size)
    steps = round(seconds / params.dt)
    cap = int(seconds / 0.1) + 2
    events = np.zeros((torque.size, cap, 3))
    counts = np.zeros(torque.size, dtype=np.int64)
    compiled.msi_chunk(
        sim._state,
        sim._pp,
        torque,
        limit,
        params.impulse_gain,
        0.1,
        0.05,
        steps,
        0,
        events,
        counts,
    )
    return sim


def bench_single_numpy(params, steps=20000):
    sim = Simulator(params, 1, backend='numpy')
    for _ in range(2000):
        sim.step(TORQUE, False)
    return best_of(lambda: [sim.step(TORQUE, False) for _ in range(steps)]) / steps


def bench_single_compiled(params, steps):
    sim = Simulator(params, 1)
    sim.run(2000, TORQUE, False)
    return best_of(lambda: sim.run(steps, TORQUE, False)) / steps


def bench_single_msi(params, seconds):
    torque, limit = np.array([0.3]), np.array([0.05])
    msi_run(params, torque, limit, 0.01)
    steps = round(seconds / params.dt)
    return best_of(lambda: msi_run(params, torque, limit, seconds)) / steps


def bench_batch_compiled(params, n, seconds, threads):
    torque, limit = grid(n)
    chunks = np.array_split(np.arange(n), max(threads, 1) * 8)
    msi_run(params, torque[:2], limit[:2], 0.01)

    def run():
        if threads == 1:
            return msi_run(params, torque, limit, seconds)
        with ThreadPoolExecutor(threads) as pool:
            list(pool.map(lambda c: msi_run(params, torque[c], limit[c], seconds), chunks))

    c0 = time.process_time()
    wall = best_of(run, repeats=2)
    cpu = (time.process_time() - c0) / 2
    return n * round(seconds / params.dt) / wall, wall, cpu


def bench_batch_numpy(params, n, seconds):
    from robbit_control.msi import MsiCycle, MsiParams

    torque, limit = grid(n)
    sim = Simulator(params, n, backend='numpy')
    cycle = MsiCycle(
        MsiParams(torque=torque, impulse_limit=limit, impulse_gain=params.impulse_gain), n
    )
    steps = round(seconds / params.dt)
    t0 = time.perf_counter()
    for _ in range(steps):
        out = cycle.update(sim.t, sim.u[:, 3])
        sim.step(out.torque, out.brake)
    return n * steps / (time.perf_counter() - t0)


def bench_mujoco(steps, batch=64, batch_steps=20000):
    """(Python mj_step steps/s, rollout-of-1 steps/s, rollout-of-64 run·steps/s) or None."""
    try:
        import mujoco
        from mujoco import rollout
    except ImportError:
        return None
    model = mujoco.MjModel.from_xml_path(str(MJCF))
    data = mujoco.MjData(model)
    data.ctrl[0] = TORQUE
    for _ in range(2000):
        mujoco.mj_step(model, data)
    n_py = min(steps, 200000)

    def python_loop():
        for _ in range(n_py):
            mujoco.mj_step(model, data)

    py = n_py / best_of(python_loop)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state = np.zeros(mujoco.mj_stateSize(model, spec))
    mujoco.mj_getState(model, data, state, spec)
    n_c = min(steps, 200000)
    control = np.full((1, n_c, 1), TORQUE)
    out = np.zeros((1, n_c, state.size))
    c_loop = n_c / best_of(lambda: rollout.rollout(model, data, state[None], control, state=out))
    datas = [mujoco.MjData(model) for _ in range(2)]
    init = np.repeat(state[None], batch, axis=0)
    control_b = np.full((batch, batch_steps, 1), TORQUE)
    out_b = np.zeros((batch, batch_steps, state.size))
    wall = best_of(
        lambda: rollout.rollout(model, datas, init, control_b, state=out_b),
        repeats=2,
    )
    return py, c_loop, batch * batch_steps / wall


START_SNIPPET = """
import time
t0 = time.perf_counter()
import numpy as np
from robbit_sim.physics import RobotParams
from robbit_sim.hardware import build_hardware
from robbit_sim.sim_params import SIM_SPECS, defaults
from robbit_analysis.sweep import simulate_chunk
hw = build_hardware(defaults(SIM_SPECS))
hw.advance()
simulate_chunk(np.array([0.2]), np.array([0.05]), 0.01, 0.005)
from robbit_sim.physics import Simulator
Simulator(RobotParams(), 1).step(0.1, False)
print(time.perf_counter() - t0)
"""


def bench_start(cache_dir):
    """Seconds from interpreter start to the first compiled period + sweep chunk + step."""
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache_dir))
    t0 = time.perf_counter()
    out = subprocess.run(
        [sys.executable, '-c', START_SNIPPET], env=env, capture_output=True, text=True, check=True
    )
    return time.perf_counter() - t0, float(out.stdout.split()[-1])


def load_note():
    try:
        one, five, fifteen = os.getloadavg()
        return f'load average {one:.2f} {five:.2f} {fifteen:.2f}'
    except OSError:
        return ''


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--n', type=int, default=900, help='batch size')
    parser.add_argument('--sim-time', type=float, default=20.0, help='batch sim time [s]')
    parser.add_argument('--numpy-time', type=float, default=0.5, help='numpy batch sim time [s]')
    parser.add_argument('--single-steps', type=int, default=5_000_000)
    parser.add_argument('--no-mujoco', action='store_true')
    parser.add_argument('--no-start', action='store_true', help='skip the process-start figures')
    args = parser.parse_args()
    params = RobotParams()
    print(f'bench_physics ({load_note()}, {os.cpu_count()} cores)')

    if not args.no_start:
        with tempfile.TemporaryDirectory() as cache:
            cold = bench_start(cache)
            warm = bench_start(cache)
        print('process start to first compiled period + sweep chunk + step (fresh interpreter)')
        print(f'  cold (empty numba cache, compiles)  {cold[0]:6.2f} s wall ({cold[1]:.2f} s in)')
        print(f'  warm (cache filled)                 {warm[0]:6.2f} s wall ({warm[1]:.2f} s in)')

    ref1 = bench_single_numpy(params)
    one = bench_single_compiled(params, args.single_steps)
    one_ellipse = bench_single_compiled(params.replace(shape=ELLIPSE), args.single_steps)
    one_msi = bench_single_msi(params, args.single_steps * params.dt)
    mj = None if args.no_mujoco else bench_mujoco(args.single_steps)
    print('one robot, steps/s')
    print(f'  numpy Simulator.step (reference)      {1 / ref1 / 1e3:10.1f} k')
    print(f'  compiled Simulator.run, torque held   {1 / one / 1e6:10.2f} M  (target >= 20 M)')
    print(f'  compiled Simulator.run, {ELLIPSE} {1 / one_ellipse / 1e6:7.2f} M')
    print(f'  compiled chunk with the MSI cycle     {1 / one_msi / 1e6:10.2f} M')
    print(f'  ratio compiled / numpy                {ref1 / one:10.0f} x')
    if mj:
        py, c_loop, _ = mj
        print(f'  MuJoCo mj_step from Python            {py / 1e3:10.1f} k')
        print(f'  MuJoCo C loop (rollout of 1)          {c_loop / 1e3:10.1f} k')
        ratio = 1 / one / c_loop
        print(f'  ratio compiled / MuJoCo C loop        {ratio:10.1f} x  (target >= 60)')
        print(f'  ratio compiled MSI / MuJoCo C loop    {1 / one_msi / c_loop:10.1f} x')

    n = args.n
    steps = round(args.sim_time / params.dt)
    rate1, wall1, cpu1 = bench_batch_compiled(params, n, args.sim_time, 1)
    rate2, wall2, cpu2 = bench_batch_compiled(params, n, args.sim_time, 2)
    rate_np = bench_batch_numpy(params, n, args.numpy_time)
    print(f'batch of {n} with the MSI cycle, {args.sim_time:g} s of sim time, run*steps/s')
    work = n * steps
    print(
        f'  compiled, 1 thread                    {rate1 / 1e6:10.2f} M  ({wall1:.2f} s wall, '
        f'{work / cpu1 / 1e6:.1f} M per CPU s)'
    )
    print(
        f'  compiled, 2 threads                   {rate2 / 1e6:10.2f} M  ({wall2:.2f} s wall, '
        f'{cpu2 / wall2:.2f} cores busy; target >= 50 M)'
    )
    print(
        f'  numpy reference ({args.numpy_time:g} s measured)       {rate_np / 1e6:10.2f} M  '
        f'({n * steps / rate_np:.1f} s wall projected)'
    )
    print(f'  ratio compiled 2 threads / numpy      {rate2 / rate_np:10.1f} x')
    if mj:
        print(f'  MuJoCo rollout of 64 (2 threads)      {mj[2] / 1e6:10.3f} M')
        print(f'  ratio compiled 2 threads / MuJoCo 64  {rate2 / mj[2]:10.0f} x')
    sim = msi_run(params, *grid(n), 2.0)
    print(
        f'  check: 2 s from rest, mean x {sim.q[:, 0].mean():.3f} m, '
        f'solver fallbacks {sim.solver_fallbacks}'
    )
    print(f'({load_note()})')


if __name__ == '__main__':
    main()
