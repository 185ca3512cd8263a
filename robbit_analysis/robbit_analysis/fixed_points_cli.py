"""`fixed_points` executable: fixed-point controls and their stability on an angle x energy grid.

    robbit-fixed-points --angle -1.4:-0.1:150 --energy 0.05:1.5:150 --out DIR

Writes DIR/fixed_points.csv (docs/design.md §6 columns first: takeoff_angle,
takeoff_energy, torque, impulse_limit, eig_max_abs, status; then orbit, phi_dot, residual,
eig_step_change, speed, impulse_per_distance, period, flight_fraction) and the maps
DIR/fp_torque.png (paper Fig 4a), DIR/fp_impulse.png (Fig 4b) and DIR/fp_stability.png
(Fig 5a: |lambda|max, unstable points dotted). ROS-free; see robbit_analysis.theory.
Workers are threads (the compiled search releases the GIL); --backend numpy runs the
reference on processes. matplotlib is imported only to plot.
"""

import argparse
import csv
from pathlib import Path
import sys
import time

import numpy as np

from robbit_analysis.sweep import (
    add_mass_model_argument,
    add_shape_argument,
    parse_range,
    robot_or_error,
)
from robbit_analysis.theory.fixed_points import FixedPointGrid, fixed_point_grid
from robbit_analysis.theory.return_map import TORQUE_REFERENCES, MapParams


def write_csv(grid, path):
    rows = grid.rows()
    with open(path, 'w', newline='') as f:
        writer = csv.DictWriter(f, fieldnames=list(FixedPointGrid.COLUMNS), lineterminator='\n')
        writer.writeheader()
        for row in rows:
            writer.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in row.items()})


def read_csv(path):
    """FixedPointGrid back from a fixed_points.csv (for re-plotting)."""
    with open(path, newline='') as f:
        rows = list(csv.DictReader(f))
    angles = np.array(sorted({float(r['takeoff_angle']) for r in rows}))
    energies = np.array(sorted({float(r['takeoff_energy']) for r in rows}))
    shape = (angles.size, energies.size)
    index = {(float(r['takeoff_angle']), float(r['takeoff_energy'])): r for r in rows}
    values = {}
    for name in FixedPointGrid.COLUMNS[2:]:
        text = name in ('status', 'orbit')
        arr = np.empty(shape, dtype=object if text else float)
        for i, a in enumerate(angles):
            for j, e in enumerate(energies):
                v = index[(a, e)][name]
                arr[i, j] = v if text else float(v)
        values[name] = arr
    return FixedPointGrid(angles=angles, energies=energies, **values)


def _edges(v):
    if v.size == 1:
        return np.array([v[0] - 0.5, v[0] + 0.5])
    mid = 0.5 * (v[1:] + v[:-1])
    return np.concatenate([[2 * v[0] - mid[0]], mid, [2 * v[-1] - mid[-1]]])


def plot_maps(grid, out_dir):
    """The three maps (Fig 4a, 4b, 5a analogues) as PNGs in out_dir; returns their paths."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    admissible = np.isin(grid.status, ('stable', 'unstable'))
    xa, ye = _edges(grid.angles), _edges(grid.energies)
    paths = []
    specs = (
        (
            'fp_torque.png',
            grid.torque,
            'fixed-point torque T* [N·m]',
            'viridis',
            'Fig 4a analogue: fixed-point torque',
        ),
        (
            'fp_impulse.png',
            grid.impulse_limit,
            'fixed-point impulse limit dζ* [N·m·s]',
            'viridis',
            'Fig 4b analogue: fixed-point impulse limit',
        ),
        (
            'fp_stability.png',
            grid.eig_max_abs,
            '|λ|max of the linearised map (eq 18)',
            'coolwarm',
            'Fig 5a analogue: stability (dots: |λ|max > 1)',
        ),
    )
    for name, values, label, cmap, title in specs:
        fig, ax = plt.subplots(figsize=(6.4, 4.6), dpi=100)
        data = np.ma.masked_invalid(np.where(admissible, values, np.nan).astype(float))
        kwargs = {}
        if name == 'fp_stability.png':
            kwargs = dict(vmin=min(0.8, float(np.nanmin(data)) if data.count() else 0.8), vmax=1.2)
        mesh = ax.pcolormesh(xa, ye, data.T, cmap=cmap, shading='flat', **kwargs)
        fig.colorbar(mesh, ax=ax, label=label)
        if name == 'fp_stability.png':
            ii, jj = np.nonzero(grid.status == 'unstable')
            ax.plot(grid.angles[ii], grid.energies[jj], 'k.', ms=1.5 if ii.size > 2000 else 3)
        # Cells without an admissible fixed point, by reason (white: energy below posture).
        for reason, colour in (
            ('friction_above_mu', '#c6dbef'),
            ('pulling_ground', '#fdd0a2'),
            ('no_fixed_point', '#d9d9d9'),
            ('no_takeoff', '#d9d9d9'),
        ):
            mask = grid.status == reason
            if mask.any():
                shade = np.ma.masked_where(~mask, np.ones(mask.shape))
                ax.pcolormesh(
                    xa,
                    ye,
                    shade.T,
                    cmap=matplotlib.colors.ListedColormap([colour]),
                    shading='flat',
                )
                ax.plot([], [], 's', color=colour, label=reason.replace('_', ' '))
        ax.set_xlabel('take-off angle φ0 [rad]')
        ax.set_ylabel('take-off energy [J]')
        ax.set_title(title)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7, loc='upper left')
        fig.tight_layout()
        path = out_dir / name
        fig.savefig(path)
        plt.close(fig)
        paths.append(path)
    return paths


def build_parser():
    parser = argparse.ArgumentParser(
        prog='fixed_points',
        description='Fixed-point controls beta* = (T*, dzeta*) of the '
        'no-slip return map on a take-off angle x take-off energy grid, their stability and '
        'the Fig 4a/4b/5a maps.',
    )
    parser.add_argument('--angle', required=True, help='take-off angles [rad], A or A:B:N')
    parser.add_argument('--energy', required=True, help='take-off energies [J], A or A:B:N')
    parser.add_argument('--out', required=True, help='output directory')
    parser.add_argument(
        '--processes', type=int, default=None, help='local processes (default: all cores)'
    )
    parser.add_argument('--chunk-size', type=int, default=1024, help='cells per task')
    parser.add_argument(
        '--torque-gating',
        choices=('hold', 'contact'),
        default='hold',
        help="'hold': torque off for 0.1 s after the brake, not gated by "
        "contact (the sim and the stack); 'contact': torque from touchdown "
        "(the paper's idealisation)",
    )
    parser.add_argument(
        '--torque-reference',
        choices=TORQUE_REFERENCES,
        default='motor',
        help="side of the gear the torques T* are given on: 'motor' (default, the flywheel "
        "gets gear_ratio x T; docs/fidelity.md) or 'flywheel'",
    )
    add_mass_model_argument(parser)
    add_shape_argument(parser)
    parser.add_argument(
        '--no-classify',
        action='store_true',
        help='skip iterating unstable points to find their orbits',
    )
    parser.add_argument(
        '--backend',
        choices=('numba', 'numpy'),
        default='numba',
        help="'numba': compiled search on threads (default); 'numpy': the reference, on "
        'processes (same results to round-off)',
    )
    parser.add_argument('--no-plot', action='store_true')
    parser.add_argument('--no-progress', action='store_true')
    return parser


def _join_negative_values(argv):
    """Let `--angle -1.4:-0.1:150` through: argparse takes a leading '-' for an option."""
    out = []
    for arg in argv:
        if (
            out
            and out[-1] in ('--angle', '--energy')
            and arg[:1] == '-'
            and arg[1:2].isdigit() | (arg[1:2] == '.')
        ):
            out[-1] = f'{out[-1]}={arg}'
        else:
            out.append(arg)
    return out


def main(argv=None):
    parser = build_parser()
    args = parser.parse_args(_join_negative_values(sys.argv[1:] if argv is None else argv))
    try:
        angles = parse_range(args.angle, '--angle')
        energies = parse_range(args.energy, '--energy')
    except argparse.ArgumentTypeError as exc:
        parser.error(str(exc))
    if np.any(energies < 0):
        parser.error('--energy: take-off energies must be >= 0 J')
    if np.any(np.abs(angles) >= np.pi):
        parser.error('--angle: take-off angles must lie in (-pi, pi) rad')
    if args.chunk_size < 1 or (args.processes is not None and args.processes < 1):
        parser.error('--chunk-size and --processes must be >= 1')
    import os

    processes = args.processes or os.cpu_count() or 1
    params = MapParams.from_robot(
        robot_or_error(parser, mass_model=args.mass_model, shape=args.shape),
        torque_gating=args.torque_gating,
        torque_reference=args.torque_reference,
    )
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    grid = fixed_point_grid(
        angles,
        energies,
        params,
        processes=processes,
        chunk_size=args.chunk_size,
        progress=not args.no_progress,
        classify=not args.no_classify,
        backend=args.backend,
    )
    wall = time.perf_counter() - start
    write_csv(grid, out / 'fixed_points.csv')
    counts = {s: int(np.sum(grid.status == s)) for s in np.unique(grid.status)}
    print(
        f'fixed_points: {grid.status.size} cells in {wall:.1f} s '
        f'({grid.status.size / wall:.0f} cells/s): {counts} -> {out / "fixed_points.csv"}'
    )
    if not args.no_plot:
        for path in plot_maps(grid, out):
            print(f'plot -> {path}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
