"""Benchmark: system identification (robbit-identify) against runs whose truth is known.

Four figures, issue 21's targets:

- recovery: two `robbit-stack` runs (lockstep, 20 s) with sim_node's body inertia,
  eccentricity, friction, servo travel time and torque constant each moved 5-20 % from the
  defaults the controller assumes (mocap noise, latency, dropouts at their defaults), each
  identified from its bag alone: true value, estimate, 95 % interval, error;
- speed: the wall time of those fits (target: a 20 s bag in <= 60 s), with the host's steal;
- prediction: the first draw's fit predicting a held-out stack run of the same robot under
  another control (brake_trigger torque and impulse limit changed): per-hop residual RMS of x
  and phi with the fitted, the true and the default parameters;
- coverage: N in-process closed-loop runs (robbit_analysis.identify.closed_loop: the stack's
  controller classes and the sim's hardware in lockstep; seeds and parameter draws), each
  identified: the share of 95 % intervals holding the truth (target 90-99 %), per parameter,
  for the reported (hop-clustered) and the white-noise intervals.

    source ros2_ws/activate.sh; export ROS_DOMAIN_ID=<yours>
    python bench/bench_identify.py [--coverage-runs 20] [--workers 2] [--json FILE]
"""

from __future__ import annotations

import argparse
from concurrent.futures import ProcessPoolExecutor
import json
import os
import pathlib
import sys
import tempfile
import time

import numpy as np
from stack_runs import run_stack

from robbit_analysis.identify import closed_loop
from robbit_analysis.identify.fit import hop_residuals, identify
from robbit_analysis.identify.recording import read_recording
from robbit_sim.sim_params import SIM_SPECS, defaults

LATENCY = 'mocap_node.latency'
TRAVEL = 'servo travel time'
HELD_OUT_CONTROL = {'torque': 0.12, 'impulse_limit': 0.05}


def steal_ticks() -> tuple[int, int]:
    """(steal, total) jiffies of all CPUs from /proc/stat."""
    with open('/proc/stat') as f:
        fields = [int(v) for v in f.readline().split()[1:]]
    return fields[7], sum(fields)


class Steal:
    """The host's steal over a `with` block [%]."""

    def __enter__(self):
        self.start = steal_ticks()
        return self

    def __exit__(self, *exc):
        end = steal_ticks()
        self.percent = 100.0 * (end[0] - self.start[0]) / max(1, end[1] - self.start[1])


def truth_of(sim: dict, stamp: str = 'exposure') -> dict:
    """The true value of every fitted name (the mocap latency as the stamps make it)."""
    values = {**defaults(SIM_SPECS), **sim}
    values[LATENCY] = 0.006 if stamp == 'publication' else 0.0
    return values


def rows_of(result, truth: dict) -> list[dict]:
    rows = []
    for name, e in result.parameters.items():
        if e.fixed:
            continue
        t = truth[name]
        rows.append(
            {
                'name': name,
                'true': t,
                'estimate': e.estimate,
                'ci95': e.ci95,
                'ci95_white_noise': e.ci95_classic,
                'identifiable': e.identifiable,
                'error': e.estimate - t,
                'relative_error': (e.estimate - t) / t if t else None,
                'note': e.note,
            }
        )
    if result.brake is not None:
        rows.append(
            {
                'name': TRAVEL,
                'true': closed_loop.travel_time(truth),
                'estimate': result.brake.travel,
                'ci95': list(result.brake.ci95),
                'ci95_white_noise': None,
                'identifiable': True,
                'error': result.brake.travel - closed_loop.travel_time(truth),
                'relative_error': None,
                'note': '',
            }
        )
    return rows


def print_recovery(title: str, rows: list[dict]) -> None:
    print(f'\n{title}')
    print(f'  {"parameter":28s} {"true":>11s} {"estimate":>11s} {"95 % interval":>26s} error')
    for r in rows:
        if r['name'] in (LATENCY, TRAVEL):
            scale, unit = 1e3, 'ms'
            err = f'{r["error"] * 1e3:+.2f} ms'
        else:
            scale, unit = 1.0, ''
            err = f'{100 * r["relative_error"]:+.2f} %'
        ci = r['ci95']
        ci_text = (
            '(not identifiable)' if ci is None else f'[{ci[0] * scale:.5g}, {ci[1] * scale:.5g}]'
        )
        inside = '' if ci is None else ('  in' if ci[0] <= r['true'] <= ci[1] else '  OUT')
        print(
            f'  {r["name"]:28s} {r["true"] * scale:11.5g} {r["estimate"] * scale:11.5g} '
            f'{ci_text:>26s} {err}{inside} {unit}'
        )
        if r['note']:
            print(f'    {r["note"]}')


def stack_draw(out: pathlib.Path, name: str, sim: dict, control: dict | None = None) -> dict:
    args = ['--pacing', 'lockstep']
    for key, value in sim.items():
        args += ['-p', f'sim_node:{key}:={float(value)!r}']
    for key, value in (control or {}).items():
        args += ['-p', f'brake_trigger:{key}:={float(value)!r}']
    return run_stack(out, name, 20.0, args, timeout=600)


def recovery(out: pathlib.Path, seed: int) -> dict:
    sim = closed_loop.draw(np.random.default_rng(seed))
    stack_draw(out, f'draw{seed}', sim)
    rec = read_recording(out / f'draw{seed}.mcap')
    with Steal() as steal:
        t0 = time.perf_counter()
        result = identify([rec])
        seconds = time.perf_counter() - t0
    rows = rows_of(result, truth_of(sim))
    print_recovery(
        f'recovery, draw {seed} (stack, lockstep, 20 s, {result.hops_used} hops): '
        f'fit {seconds:.1f} s, host steal {steal.percent:.1f} %',
        rows,
    )
    values = dict(result.values)
    result.model.close()
    return {
        'seed': seed, 'sim': sim, 'rows': rows, 'fit_seconds': seconds,
        'steal_percent': steal.percent, 'hops': result.hops_used, 'values': values,
    }  # fmt: skip


def prediction(out: pathlib.Path, first: dict) -> dict:
    sim = first['sim']
    stack_draw(out, 'held_out', sim, HELD_OUT_CONTROL)
    rec = read_recording(out / 'held_out.mcap')
    base = {**defaults(SIM_SPECS), LATENCY: 0.0}
    truth = truth_of(sim)
    sets = {
        'fitted': {**base, **first['values']},
        'true': {n: truth[n] for n in base},
        'defaults': base,
    }
    res = {name: hop_residuals([rec], values) for name, values in sets.items()}
    print(
        f'\nprediction: draw {first["seed"]} fitted, held-out run under brake_trigger '
        f'{HELD_OUT_CONTROL} ({res["true"]["segments"]} segments)'
    )
    print(f'  {"parameters":10s} {"x RMS [mm]":>11s} {"phi RMS [mrad]":>15s}   vs true')
    for name, r in res.items():
        print(
            f'  {name:10s} {r["x_rms"] * 1e3:11.3f} {r["phi_rms"] * 1e3:15.3f}   '
            f'x {r["x_rms"] / res["true"]["x_rms"]:.3f}x, '
            f'phi {r["phi_rms"] / res["true"]["phi_rms"]:.3f}x'
        )
    return res


def coverage_run(seed: int, duration: float) -> dict:
    rng = np.random.default_rng(1000 + seed)
    sim = closed_loop.draw(rng)
    stamp = 'publication' if seed % 2 else 'exposure'
    run = closed_loop.run(None, duration, sim=sim, mocap={'seed': seed, 'stamp': stamp})
    t0 = time.perf_counter()
    try:
        result = identify([run.recording(f'coverage{seed}')])
    except ValueError as error:
        return {'seed': seed, 'error': str(error)}
    rows = rows_of(result, truth_of(sim, stamp))
    out = {'seed': seed, 'rows': rows, 'fit_seconds': time.perf_counter() - t0,
           'hops': result.hops_used, 'slip': result.slip_pieces}  # fmt: skip
    result.model.close()
    return out


def _holds(ci, true: float) -> bool:
    return ci[0] <= true <= ci[1]


def _flag(row: dict) -> str:
    """'eccentricity+' (the interval holds the truth), '-' (it does not), bare: none."""
    mark = '' if row['ci95'] is None else ('+' if _holds(row['ci95'], row['true']) else '-')
    return row['name'].split('.')[-1] + mark


def coverage(runs: int, workers: int, duration: float) -> dict:
    print(f'\ncoverage: {runs} closed-loop runs of {duration:g} s, {workers} worker(s)')
    done = []
    with Steal() as steal, ProcessPoolExecutor(workers) as pool:
        for row in pool.map(coverage_run, range(runs), [duration] * runs):
            done.append(row)
            if 'error' in row:
                print(f'  run {row["seed"]}: {row["error"]}', flush=True)
                continue
            flags = ' '.join(_flag(r) for r in row['rows'])
            print(
                f'  run {row["seed"]:2d}: {row["hops"]} hops, fit {row["fit_seconds"]:.0f} s: '
                + flags,
                flush=True,
            )
    table: dict[str, dict] = {}
    for row in done:
        for r in row.get('rows', ()):
            if r['name'] == TRAVEL:  # servo.speed_deg_per_s's interval again, in ms
                continue
            t = table.setdefault(r['name'], {'cases': 0, 'held': 0, 'held_white': 0, 'white': 0})
            if r['ci95'] is None:
                continue
            t['cases'] += 1
            t['held'] += _holds(r['ci95'], r['true'])
            if r['ci95_white_noise'] is not None:
                t['white'] += 1
                t['held_white'] += (
                    r['ci95_white_noise'][0] <= r['true'] <= r['ci95_white_noise'][1]
                )
    cases = sum(t['cases'] for t in table.values())
    held = sum(t['held'] for t in table.values())
    white = sum(t['white'] for t in table.values())
    held_white = sum(t['held_white'] for t in table.values())
    print(f'  {"parameter":28s} {"held":>10s} {"white-noise intervals":>22s}')
    for name, t in table.items():
        w = f'{t["held_white"]}/{t["white"]}' if t['white'] else '-'
        print(f'  {name:28s} {t["held"]:4d}/{t["cases"]:<4d} {w:>22s}')
    print(
        f'  all: {held}/{cases} = {100 * held / max(1, cases):.1f} % of the 95 % intervals hold '
        f'the truth (target 90-99 %); white-noise intervals {held_white}/{white} = '
        f'{100 * held_white / max(1, white):.1f} %; host steal {steal.percent:.1f} %'
    )
    return {
        'runs': done, 'table': table, 'coverage': held / max(1, cases),
        'coverage_white_noise': held_white / max(1, white), 'steal_percent': steal.percent,
    }  # fmt: skip


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--coverage-runs', type=int, default=20)
    parser.add_argument('--coverage-duration', type=float, default=20.0)
    parser.add_argument('--workers', type=int, default=min(2, os.cpu_count() or 1))
    parser.add_argument('--draws', type=int, nargs='*', default=[1, 2])
    parser.add_argument('--no-stack', action='store_true', help='coverage only')
    parser.add_argument('--json', type=pathlib.Path, help='write the figures here')
    args = parser.parse_args()
    figures: dict = {}
    with tempfile.TemporaryDirectory(prefix='bench_identify_') as tmp:
        out = pathlib.Path(tmp)
        if not args.no_stack:
            figures['recovery'] = [recovery(out, seed) for seed in args.draws]
            fits = [r['fit_seconds'] for r in figures['recovery']]
            steal = [r['steal_percent'] for r in figures['recovery']]
            print(
                f'\nspeed: 20 s bags identified in {", ".join(f"{s:.1f}" for s in fits)} s '
                f'(target <= 60 s), host steal {", ".join(f"{s:.1f}" for s in steal)} %'
            )
            figures['prediction'] = prediction(out, figures['recovery'][0])
        if args.coverage_runs:
            figures['coverage'] = coverage(
                args.coverage_runs, args.workers, args.coverage_duration
            )
    if args.json:
        args.json.write_text(json.dumps(figures, indent=1, default=float))
    return 0


if __name__ == '__main__':
    sys.exit(main())
