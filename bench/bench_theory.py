"""Benchmark of the theory tools: fixed points per second, the Fig 4 grid, sweep run*steps/s.

    python bench/bench_theory.py            # projection of the 150 x 150 grid from 60 x 60
    python bench/bench_theory.py --full     # run the 150 x 150 grid itself

Both backends: the numpy reference and the compiled kernels, in the same process.

Prints figures; asserts nothing about time (STYLE.md). Results go to bench_results/
(ignored by git) when --out is given.
"""

import argparse
import os
from pathlib import Path
import sys
import tempfile
import time

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
for pkg in ('robbit_analysis', 'robbit_sim', 'robbit_control'):
    sys.path.insert(0, str(ROOT / pkg))

from robbit_analysis import sweep  # noqa: E402
from robbit_analysis.theory.fixed_points import fixed_point_grid  # noqa: E402
from robbit_analysis.theory.return_map import MapParams, return_map  # noqa: E402

ANGLES = (-1.4, -0.1)
ENERGIES = (0.05, 1.5)


def bench_map(backend, n=2000, threads=1):
    """Return map cycles/s on a batch of n random take-off states (Fig 4 region)."""
    p = MapParams.default()
    rng = np.random.default_rng(0)
    phi = rng.uniform(-1.0, -0.3, n)
    w = rng.uniform(-4.0, -2.0, n)
    return_map(phi[:2], w[:2], 0.25, 0.055, p, backend=backend)  # compile / load
    start = time.perf_counter()
    cpu = time.process_time()
    if threads == 1:
        return_map(phi, w, 0.25, 0.055, p, backend=backend)
    else:
        from concurrent.futures import ThreadPoolExecutor

        parts = np.array_split(np.arange(n), threads)
        with ThreadPoolExecutor(threads) as pool:
            list(
                pool.map(
                    lambda i: return_map(phi[i], w[i], 0.25, 0.055, p, backend=backend), parts
                )
            )
    wall = time.perf_counter() - start
    cpu = time.process_time() - cpu
    print(
        f'return map [{backend}]: {n / wall:,.0f} cycles/s (batch of {n}, {threads} thread(s); '
        f'{n / cpu:,.0f} per CPU-s)'
    )
    return n / wall


def bench_grid(n, processes, backend):
    p = MapParams.default()
    angles = np.linspace(*ANGLES, n)
    energies = np.linspace(*ENERGIES, n)
    chunk = 512 if backend == 'numpy' else 256
    start = time.perf_counter()
    grid = fixed_point_grid(
        angles, energies, p, processes=processes, chunk_size=chunk, backend=backend
    )
    wall = time.perf_counter() - start
    cells = n * n
    found = int(np.isin(grid.status, ('stable', 'unstable')).sum())
    print(
        f'fixed points [{backend}] {n}x{n} on {processes} worker(s): {wall:.1f} s, '
        f'{cells / wall:.0f} cells/s, {found / wall:.0f} admissible fixed points/s '
        f'({found} of {cells} cells)'
    )
    return wall / cells


def bench_sweep(robots, duration, processes_label, **kwargs):
    steps = round(duration / 2e-4)
    with tempfile.TemporaryDirectory() as tmp:
        torque = np.linspace(0.1, 0.3, robots)
        limit = np.full(robots, 0.058)
        start = time.perf_counter()
        sweep.run_sweep(
            torque,
            limit,
            duration,
            tmp,
            window=duration / 2,
            progress=False,
            chunk_size=max(1, robots // 2),
            **kwargs,
        )
        wall = time.perf_counter() - start
    print(
        f'sweep {robots} robots x {duration:g} s ({processes_label}): {wall:.1f} s, '
        f'{robots * steps / wall:,.0f} run*steps/s'
    )


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--full', action='store_true', help='run the 150 x 150 grid')
    parser.add_argument('--no-dask', action='store_true')
    args = parser.parse_args()
    cores = os.cpu_count() or 1
    print(f'machine: {cores} core(s), load average {os.getloadavg()[0]:.2f}')
    ref = bench_map('numpy')
    fast = bench_map('numba', n=20000)
    print(f'  -> compiled / numpy: {fast / ref:.1f}x (same process); target >= 300 k cycles/s')
    bench_map('numba', n=20000, threads=cores)
    per_cell = bench_grid(20, 1, 'numpy')
    print(f'  -> numpy 150x150 on 1 core: {per_cell * 22500 / 60:.1f} min (projected)')
    per_cell = bench_grid(30, 1, 'numba')
    print(f'  -> numba 150x150 on 1 core: {per_cell * 22500:.0f} s (projected)')
    if args.full:
        per_cell = bench_grid(150, cores, 'numba')
        print(
            f'  -> 150x150 on {cores} threads: {per_cell * 22500:.0f} s (measured; target <= 60 s)'
        )
    else:
        per_cell = bench_grid(60, cores, 'numba')
        print(
            f'  -> 150x150 on {cores} threads: {per_cell * 22500:.0f} s (projected from 60x60; '
            'target <= 60 s)'
        )
    print(f'load average {os.getloadavg()[0]:.2f}')
    bench_sweep(64, 2.0, f'{cores} local processes', workers=cores)
    if not args.no_dask:
        from distributed import LocalCluster

        with LocalCluster(
            n_workers=2,
            threads_per_worker=1,
            processes=True,
            host='127.0.0.1',
            dashboard_address=None,
        ) as cluster:
            bench_sweep(64, 2.0, '2-worker LocalCluster', scheduler=cluster.scheduler_address)


if __name__ == '__main__':
    main()
