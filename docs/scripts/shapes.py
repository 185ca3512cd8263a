"""Fig 3-style comparison of foot shapes: the disc against a few ellipses (docs/theory.md).

ROS-free and compiled (`robbit_analysis.sweep.simulate_chunk`: robbit_sim physics + the stack's
MSI cycle, ideal sensing, ideal brake, torque on the flywheel, mass model 'total'). For each
shape it runs

- the paper's Fig 3 control T = 0.38 N*m, dzeta_lim = 0.052 N*m*s from rest for 4 s and keeps
  the CoM path (Fig 3 itself: the trajectories);
- a Fig 7-style grid (T 0.1-0.4 N*m x dzeta_lim 0.03-0.08 N*m*s, 16 x 16) from rest for 20 s:
  speed and impulse per distance over the last 10 s (the cost of transport axis of Fig 7),
  the lower envelope of impulse per distance in speed bands.

Shapes: the disc R = 0.2 m, a = 0.1 m (Table I); ellipses with the same CoM offset a = 0.1 m,
wider (A > B) and taller (A < B) than the disc; and the two slender ellipses of the paper's
Fig 3 (semi-axes 0.75 R x 0.25 R and 0.5 R x 0.25 R, lying flat) whose CoM offset the paper
does not give: here a = B / 2, as the disc's a = R / 2.

Writes docs/img/shapes_fig3.png and prints the markdown table of docs/theory.md.
Run: python docs/scripts/shapes.py
"""

import pathlib
import time

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt
import numpy as np

from robbit_analysis.sweep import simulate_chunk
from robbit_control.msi import MsiCycle, MsiParams
from robbit_sim.physics import RobotParams, Simulator

OUT = pathlib.Path(__file__).resolve().parents[1] / 'img' / 'shapes_fig3.png'
FIG3 = (0.38, 0.052)  # the paper's Fig 3 control
SHAPES = [
    ('disc', 0.1, 'disc R 0.2, a 0.1'),
    ('ellipse:0.24:0.18', 0.1, 'ellipse 0.24 x 0.18, a 0.1'),
    ('ellipse:0.2:0.15', 0.1, 'ellipse 0.2 x 0.15, a 0.1'),
    ('ellipse:0.18:0.22', 0.1, 'ellipse 0.18 x 0.22, a 0.1'),
    ('ellipse:0.15:0.05', 0.025, 'ellipse 0.15 x 0.05, a 0.025 (Fig 3)'),
    ('ellipse:0.1:0.05', 0.025, 'ellipse 0.1 x 0.05, a 0.025 (Fig 3)'),
]
BANDS = [(0.1, 0.2), (0.2, 0.3), (0.3, 0.4), (0.4, 0.6)]  # speed bands [m/s] of the table


def trajectory(robot, seconds=4.0, every=25):
    """CoM (x, y) every `every` steps under the Fig 3 control from rest (the compiled Simulator
    stepped with the stack's MsiCycle, as the numpy sweep reference does)."""
    params = RobotParams(**robot)
    sim = Simulator(params, 1)
    cycle = MsiCycle(
        MsiParams(
            torque=FIG3[0],
            impulse_limit=FIG3[1],
            impulse_gain=params.impulse_gain,
            hold_time=0.1,
            release_delay=0.05,  # as the sweep
        ),
        1,
    )
    path = []
    for k in range(round(seconds / params.dt)):
        out = cycle.update(sim.t, sim.u[:, 3])
        sim.step(out.torque, out.brake)
        if k % every == 0:
            path.append(sim.q[0, :2].copy())
    return np.array(path)


def main():
    torque = np.linspace(0.1, 0.4, 16)
    limit = np.linspace(0.03, 0.08, 16)
    tt, dd = np.meshgrid(torque, limit, indexing='ij')
    fig, (ax_path, ax_cot) = plt.subplots(2, 1, figsize=(7.0, 8.0), dpi=110)
    colours = plt.cm.tab10(np.arange(len(SHAPES)))
    table = []
    for (spec, a, label), colour in zip(SHAPES, colours, strict=True):
        robot = dict(shape=spec, eccentricity=a)
        t0 = time.perf_counter()
        fig3 = simulate_chunk(np.array([FIG3[0]]), np.array([FIG3[1]]), 20.0, 10.0, robot)[0]
        rows = simulate_chunk(tt.ravel(), dd.ravel(), 20.0, 10.0, robot)
        wall = time.perf_counter() - t0
        speed = np.array([r['speed'] for r in rows])
        ipd = np.array([r['impulse_per_distance'] for r in rows])
        ok = np.isfinite(ipd) & (speed > 0.02) & (ipd > 0)
        path = trajectory(robot, seconds=4.0, every=50)
        ax_path.plot(path[:, 0], path[:, 1], color=colour, lw=1.2, label=label)
        ax_cot.scatter(ipd[ok], speed[ok], s=10, color=colour, label=label, alpha=0.8)
        best = []
        for lo, hi in BANDS:
            sel = ok & (speed >= lo) & (speed < hi)
            best.append(f'{np.min(ipd[sel]):.3f}' if sel.any() else '—')
        periodic = sum(r['gait'] == 'period-1' for r in rows)
        table.append(
            f'| {label} | {fig3["speed"]:.3f} | {fig3["impulse_per_distance"]:.3f} | '
            f'{fig3["gait"]} | {ok.sum()}/{len(rows)} | {periodic} | ' + ' | '.join(best) + ' |'
        )
        print(f'{spec} (a {a}): {len(rows) + 1} runs of 20 s in {wall:.1f} s', flush=True)
    ax_path.set_xlabel('x [m]')
    ax_path.set_ylabel('CoM height y [m]')
    ax_path.set_title(f'Fig 3 control T = {FIG3[0]} N·m, dζ_lim = {FIG3[1]} N·m·s, 4 s from rest')
    ax_path.legend(fontsize=7, loc='upper left')
    ax_path.grid(True, alpha=0.3)
    ax_cot.set_xscale('log')
    ax_cot.set_xlabel('impulse per distance dζ/x [N·m·s/m] (last 10 s of 20 s from rest)')
    ax_cot.set_ylabel('speed [m/s]')
    ax_cot.set_title('T 0.1-0.4 N·m × dζ_lim 0.03-0.08 N·m·s (16 × 16) per shape')
    ax_cot.grid(True, which='both', alpha=0.3)
    ax_cot.legend(fontsize=7, loc='upper right')
    fig.tight_layout()
    fig.savefig(OUT)
    print(f'plot -> {OUT}')
    bands = ' | '.join(f'min dζ/x, {lo}-{hi} m/s' for lo, hi in BANDS)
    print(
        f'\n| shape | Fig 3 control: speed [m/s] | dζ/x [N·m·s/m] | gait | moving cells | '
        f'period-1 cells | {bands} |'
    )
    print('|' + ' --- |' * (6 + len(BANDS)))
    print('\n'.join(table))


if __name__ == '__main__':
    main()
