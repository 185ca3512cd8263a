"""The paper's experimental observables against the model under each reading (docs/fidelity.md).

Readings: torque_reference (flywheel | motor: the flywheel gets 2.4 T) x mass_model
(total | body). ROS-free and compiled: `robbit_analysis.sweep.simulate_chunk` (robbit_sim
physics + the stack's MSI cycle, ideal sensing, ideal brake), so the whole script takes a few
seconds. For each reading it runs

- the Fig 11 experiment control T = 0.16 N*m, dzeta_lim = 0.059 N*m*s from rest for 20 s:
  period T_C (mean stride of the last 10 s), charge fraction (torque-on time per cycle,
  stride - hold time, over the stride), flight fraction, gait, and the hops until the strides
  settle (every later stride within 2 % of the one two before: period-1 or period-2);
- the Table I experiment controls (T in [0.1, 0.3] N*m, dzeta_lim in [0.04, 0.07] N*m*s, a
  9 x 7 grid) for 6 s each, as the experiments of Fig 12 (speed and dzeta/x over the last
  4 s), and their ratio to the inelastic cube of eq 21 at the same speed.

- the Fig 11 analogue: the CoM trajectories x, y, phi of the Fig 11 control over one control
  cycle (brake to brake, in percent), the last ten cycles of 20 s from rest overlaid
  (robbit_sim's Simulator driven by the MSI cycle at every physics step, as
  docs/scripts/first_run.py).

Writes docs/img/fidelity_fig12.png and docs/img/fidelity_fig11.png and prints the markdown
table of docs/fidelity.md.
Run: python docs/scripts/fidelity.py
"""

import itertools
import pathlib
import sys

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt
import numpy as np

from robbit_analysis.sweep import simulate_chunk, torque_scale
from robbit_analysis.theory.cube import cube_line_for
from robbit_control.msi import MsiCycle, MsiParams
from robbit_sim.physics import RobotParams, Simulator

HOLD = 0.1  # [s] torque off after a brake (sweep and stack default)
DEMO = (0.16, 0.059)  # Fig 11 experiment control
READINGS = [(ref, mass) for ref in ('flywheel', 'motor') for mass in ('total', 'body')]
OUT = pathlib.Path(__file__).resolve().parents[1] / 'img' / 'fidelity_fig12.png'
OUT_FIG11 = OUT.with_name('fidelity_fig11.png')
CYCLES = 10  # Fig 11: the simulation's ten consecutive hops


def settle_hops(times, tol=0.02):
    """Hops before the gait settles: from then on every stride is within tol of the stride two
    before (a period-1 or period-2 gait; the paper's "periodic after a few transient hops").
    None: not settled within the run (the last 8 strides do not repeat)."""
    strides = np.diff(times)
    if strides.size < 10:
        return None
    ok = np.abs(strides[2:] - strides[:-2]) <= tol * strides[2:]
    if not ok[-8:].all():
        return None
    bad = np.flatnonzero(~ok)
    return int(bad[-1] + 3) if bad.size else 1


def demo_run(reference, mass_model):
    rows, events = simulate_chunk(
        np.array([DEMO[0]]),
        np.array([DEMO[1]]),
        20.0,
        10.0,
        robot={'mass_model': mass_model},
        return_events=True,
        torque_reference=reference,
    )
    row = rows[0]
    times = np.array([e[0] for e in events[0]])
    period = row['period']
    return dict(
        period=period,
        charge=(period - HOLD) / period,
        flight=row['flight_fraction'],
        gait=row['gait'],
        settle=settle_hops(times),
        speed=row['speed'],
        ipd=row['impulse_per_distance'],
    )


def table_one_grid(reference, mass_model):
    tt, dd = np.meshgrid(np.linspace(0.1, 0.3, 9), np.linspace(0.04, 0.07, 7), indexing='ij')
    rows, events = simulate_chunk(
        tt.ravel(), dd.ravel(), 6.0, 4.0, robot={'mass_model': mass_model},
        torque_reference=reference, return_events=True,
    )  # fmt: skip
    settle = [settle_hops(np.array([e[0] for e in ev]), tol=0.05) for ev in events]
    speed = np.array([r['speed'] for r in rows])
    ipd = np.array([r['impulse_per_distance'] for r in rows])
    period = np.array([r['period'] for r in rows])
    gait = np.array([r['gait'] for r in rows])
    params = RobotParams(mass_model=mass_model)
    ok = np.isfinite(ipd) & (speed > 0.0)
    ratio = cube_line_for(params, speed[ok]) / ipd[ok]
    return dict(
        speed=speed, ipd=ipd, period=period, gait=gait, ok=ok, ratio=ratio, params=params,
        settle=settle,
    )  # fmt: skip


def trajectories(mass_model, references, duration=20.0):
    """(t, x, y, phi) of the Fig 11 control from rest and the brake times, one robot per
    torque reference (a row each), ideal sensing and brake."""
    params = RobotParams(mass_model=mass_model)
    n = len(references)
    torque = np.array([DEMO[0] * torque_scale(ref, params.gear_ratio) for ref in references])
    msi = MsiParams(torque, DEMO[1], hold_time=HOLD, release_delay=0.05,
                    impulse_gain=params.impulse_gain)  # fmt: skip
    sim, cycle = Simulator(params, n), MsiCycle(msi, n)
    steps = round(duration / params.dt)
    every = 5  # 1 kHz trace
    trace = np.empty((steps // every, 4, n))
    brakes = [[] for _ in range(n)]
    for k in range(steps):
        out = cycle.update(sim.t, sim.u[:, 3])
        for i in np.flatnonzero(out.triggered):
            brakes[i].append(sim.t)
        sim.step(out.torque, out.brake)
        if k % every == every - 1:
            row = trace[k // every]
            row[0], row[1], row[2], row[3] = sim.t, sim.q[:, 0], sim.q[:, 1], sim.q[:, 2]
    return trace, [np.array(b) for b in brakes]


def plot_fig11(out=OUT_FIG11):
    """Fig 11 analogue per reading: x (from the cycle's start), y, phi over one control
    cycle, the last CYCLES cycles overlaid. Returns {reading: (x per cycle [m], y range)}."""
    references = ('flywheel', 'motor')
    fig, axes = plt.subplots(3, 4, figsize=(10, 6), dpi=90, sharex=True, sharey='row')
    figures = {}
    column = 0
    for mass in ('total', 'body'):
        trace, brakes = trajectories(mass, references)
        for i, ref in enumerate(references):
            t, x, y, phi = trace[:, 0, i], trace[:, 1, i], trace[:, 2, i], trace[:, 3, i]
            edges = brakes[i][-CYCLES - 1 :]
            advance, heights = [], []
            for a, b in itertools.pairwise(edges):
                sel = (t >= a) & (t < b)
                progress = 100.0 * (t[sel] - a) / (b - a)
                axes[0, column].plot(progress, x[sel] - x[sel][0], 'r', lw=0.7)
                axes[1, column].plot(progress, y[sel], 'r', lw=0.7)
                axes[2, column].plot(progress, phi[sel], 'r', lw=0.7)
                advance.append(x[sel][-1] - x[sel][0])
                heights.append(np.ptp(y[sel]))
            figures[(ref, mass)] = (float(np.mean(advance)), float(np.mean(heights)),
                                    float(np.mean(np.diff(edges))))  # fmt: skip
            axes[0, column].set_title(f'torque {ref}, mass {mass}', fontsize=9)
            column += 1
    for ax, label in zip(axes[:, 0], ('x − x₀ [m]', 'y [m]', 'φ [rad]'), strict=True):
        ax.set_ylabel(label)
    for ax in axes.ravel():
        ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel('control cycle [%]')
    fig.suptitle(
        f'Fig 11 analogue: T = {DEMO[0]} N·m, dζ_lim = {DEMO[1]} N·m·s, the last {CYCLES} '
        'cycles of 20 s from rest (brake to brake)',
        fontsize=10,
    )
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)
    print(f'plot -> {out}', file=sys.stderr)
    print('| reading (torque, mass) | cycle [s] | x per cycle [m] | y range per cycle [m] |')
    print('|---|---|---|---|')
    for (ref, mass), (advance, height, cycle) in figures.items():
        print(f'| {ref}, {mass} | {cycle:.3f} | {advance:.3f} | {height:.4f} |')
    return figures


def main(out=OUT):
    plot_fig11()
    results = {}
    for reading in READINGS:
        results[reading] = (demo_run(*reading), table_one_grid(*reading))
    print(
        '| reading (torque, mass) | T_C [s] | charge / T_C | flight / T_C | gait (last 10 s) '
        '| hops to settle | Table I grid: T_C [s] | speed [m/s] | dζ/x [N·m·s/m] '
        '| cube ε=0 / model dζ/x | period-1 share | settled in 6 s (5 %) |'
    )
    print('|' + '---|' * 12)
    for (ref, mass), (d, g) in results.items():
        ok = g['ok']
        settle = '—' if d['settle'] is None else str(d['settle'])
        p1 = float(np.mean(g['gait'][ok] == 'period-1')) if ok.any() else 0.0
        hops = [h for h in g['settle'] if h is not None]
        settled = f'{len(hops)}/{len(g["settle"])}'
        if hops:
            settled += f', median {int(np.median(hops))} hops'
        print(
            f'| {ref}, {mass} | {d["period"]:.3f} | {d["charge"]:.2f} | {d["flight"]:.2f} '
            f'| {d["gait"]} | {settle} '
            f'| {np.nanmin(g["period"]):.2f}–{np.nanmax(g["period"]):.2f} '
            f'| {g["speed"][ok].min():.2f}–{g["speed"][ok].max():.2f} '
            f'| {g["ipd"][ok].min():.3f}–{g["ipd"][ok].max():.3f} '
            f'| {np.median(g["ratio"]):.1f} ({g["ratio"].min():.1f}–{g["ratio"].max():.1f}) '
            f'| {p1:.2f} | {settled} |'
        )
    fig, axes = plt.subplots(2, 2, figsize=(7.6, 5.6), dpi=90, sharex=True, sharey=True)
    for ax, ((ref, mass), (d, g)) in zip(axes.ravel(), results.items(), strict=True):
        ok = g['ok']
        colours = {'period-1': 'tab:blue', 'period-2': 'tab:orange', 'irregular': 'tab:gray'}
        for name, colour in colours.items():
            sel = ok & (g['gait'] == name)
            ax.scatter(g['ipd'][sel], g['speed'][sel], s=12, color=colour, label=name)
        ax.plot(d['ipd'], d['speed'], 'r*', ms=10, label='T 0.16, dζ 0.059 (20 s)')
        x = np.geomspace(0.03, 3.0, 100)
        speed = np.linspace(0.05, 1.5, 100)
        ax.plot(cube_line_for(g['params'], speed), speed, 'b--', lw=1, label='cube ε = 0')
        ax.plot(cube_line_for(g['params'], speed) / 10.0, speed, 'b:', lw=1, label='cube / 10')
        ax.set_xscale('log')
        ax.set_xlim(x[0], x[-1])
        ax.set_ylim(0, 1.2)
        ax.set_title(f'torque {ref}, mass {mass}', fontsize=9)
        ax.grid(True, which='both', alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel('dζ/x [N·m·s/m]')
    for ax in axes[:, 0]:
        ax.set_ylabel('speed [m/s]')
    axes[0, 0].legend(fontsize=6, loc='upper right')
    fig.suptitle(
        'Fig 12 analogue: Table I experiment controls, 6 s from rest (last 4 s)', fontsize=10
    )
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)
    print(f'plot -> {out}', file=sys.stderr)
    return results


if __name__ == '__main__':
    main()
