"""``analyze BAG... --out DIR [--window S] [--salvage] [--no-plots]``: gait figures of bags.

Writes DIR/report.json (``{"bags": [entry, ...]}``, one entry per bag, docs/design.md §6 fields and
more), DIR/report.csv (the same rows, flat), and PNGs: per bag ``<name>_timeseries.png`` and
``<name>_cycles.png``, across bags ``speed_vs_impulse_per_distance.png``. Prints one summary
line per bag. Exit status: 0 all analysed, 1 some bag could not be read (named, with a hint),
2 usage errors.

Trajectory: mocap/pose when the bag has it (what a real run has), else sim/state (ground
truth); times are header stamps. Definitions: metrics.py and docs/analysis.md.
"""

from __future__ import annotations

import argparse
import csv
from dataclasses import dataclass
import json
import math
import pathlib
import sys

import numpy as np

from robbit_analysis.metrics import (
    DEFAULT_WINDOW,
    CubeParams,
    GaitFigures,
    compute_gait_figures,
)
from robbit_bag.bag import read_bag, read_columns  # a file or a bag directory
from robbit_bag.reader import BagError, Run, describe_salvage
from robbit_sim.mocap_frames import poses_to_planar

TOPICS = ('sim/state', 'mocap/pose', 'brake/events', 'motor/state')
# The fields the analysis reads (streamed as columns: memory grows with these, not the bag).
FIELDS = {
    'sim/state': ('x', 'y', 'phi', 'in_contact', 'flywheel_velocity'),
    'mocap/pose': (
        'pose.position.x',
        'pose.position.z',
        'pose.orientation.x',
        'pose.orientation.y',
        'pose.orientation.z',
        'pose.orientation.w',
    ),
    'brake/events': ('impulse',),
    'motor/state': ('torque_applied',),
}
LONG_RUN = 60.0  # [s] a longer run gets the rolling plot and a zoomed time series

# report.csv columns, in order (the docs/design.md §6 fields first).
CSV_FIELDS = (
    'name',
    'bag',
    'speed',
    'impulse_per_distance',
    'hop_frequency',
    'period',
    'gait',
    'hops',
    'window',
    'cube_impulse_per_distance',
    'cube_impulse_per_distance_087',
    'distance',
    'impulse',
    'total_hops',
    'first_brake_time',
    'transient_length',
    'transient_hops',
    'flight_fraction',
    'stride_count',
    'stride_mean',
    'stride_std',
    'stride_min',
    'stride_max',
    'stride_cv',
    'window_start',
    'window_end',
    'resets',
    'source',
    'salvaged',
    'salvage_bytes_lost',
    'salvage_messages_lost_estimate',
)


@dataclass
class RunSeries:
    """A run's arrays for metrics and plots (times [s])."""

    source: str
    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    phi: np.ndarray
    brake_t: np.ndarray
    brake_impulse: np.ndarray
    contact_t: np.ndarray | None = None
    in_contact: np.ndarray | None = None
    omega_t: np.ndarray | None = None
    omega: np.ndarray | None = None
    torque_t: np.ndarray | None = None
    torque: np.ndarray | None = None
    run_start: float | None = None  # [s] first sample of any trajectory source


def run_series(run: Run) -> RunSeries:
    """Arrays from a bag: trajectory (mocap, else ground truth), brakes, contact, ω_rel, torque."""
    state = run.topic('sim/state')
    pose = run.topic('mocap/pose')
    if pose is not None and len(pose) >= 2:
        x, y, phi = poses_to_planar(
            pose.field('pose.position.x'),
            pose.field('pose.position.z'),
            *(pose.field(f'pose.orientation.{axis}') for axis in 'xyzw'),
        )
        source, t = 'mocap', pose.t
        phi = np.unwrap(phi)
    elif state is not None and len(state) >= 2:
        source, t = 'sim', state.t
        x, y, phi = state.field('x'), state.field('y'), state.field('phi')
    else:
        raise BagError(f'{run.path}: no trajectory (neither mocap/pose nor sim/state messages)')
    brakes = run.topic('brake/events')
    series = RunSeries(
        source,
        t,
        x,
        y,
        phi,
        brakes.t if brakes is not None else np.zeros(0),
        brakes.field('impulse') if brakes is not None else np.zeros(0),
    )
    series.run_start = min(float(s.t[0]) for s in (state, pose) if s is not None and len(s))
    if state is not None and len(state):
        series.contact_t, series.in_contact = state.t, state.field('in_contact', bool)
        series.omega_t, series.omega = state.t, state.field('flywheel_velocity')
    encoder = run.topic('encoder')
    if series.omega_t is None and encoder is not None and len(encoder):
        series.omega_t, series.omega = encoder.t, encoder.field('velocity')
    motor = run.topic('motor/state')
    if motor is not None and len(motor):
        series.torque_t, series.torque = motor.t, motor.field('torque_applied')
    return series


def figures_for(series: RunSeries, *, window=DEFAULT_WINDOW, t_end=None, cube=None) -> GaitFigures:
    return compute_gait_figures(
        series.t,
        series.x,
        series.brake_t,
        series.brake_impulse,
        window=window,
        t_end=t_end,
        run_start=series.run_start,
        y=series.y,
        phi=series.phi,
        contact_t=series.contact_t,
        in_contact=series.in_contact,
        cube=cube,
        source=series.source,
    )


def analyze_bag(path, *, window=DEFAULT_WINDOW, salvage=False, t_end=None, start=None, end=None):
    """(report entry, RunSeries, GaitFigures, CubeParams) of one bag.

    start/end [s of sim time] keep only that part of the bag (read through the chunk index);
    the metrics window then ends at `end` (or t_end). A finished bag is streamed into
    columns (bag.read_columns, bounded by the fields kept); a truncated one (salvage) is read
    whole.
    """
    if salvage:
        run = read_bag(path, TOPICS, salvage=True)
    else:
        run = read_columns(path, FIELDS, start=start, end=end)
    if run.topic('sim/state') is None and run.topic('mocap/pose') is None:
        raise BagError(f'{run.path}: no trajectory (neither mocap/pose nor sim/state)')
    if run.topic('sim/state') is None:  # a real robot's bag: ω_rel from the encoder
        if salvage:
            encoder = read_bag(path, ['encoder'], salvage=True).topic('encoder')
        else:
            encoder = read_columns(path, {'encoder': ('velocity',)}, start=start, end=end)
            encoder = encoder.topic('encoder')
        if encoder is not None:
            run.topics[encoder.name] = encoder
    cube = CubeParams.from_run_parameters(run.parameters)
    series = run_series(run)
    if salvage and (start is not None or end is not None):
        series = window_series(series, start, end)
    if t_end is None and end is not None:
        t_end = end
    figures = figures_for(series, window=window, t_end=t_end, cube=cube)
    entry = report_entry(run, figures)
    return entry, series, figures, cube


def window_series(series: RunSeries, start=None, end=None) -> RunSeries:
    """The part of a series with start <= t <= end [s]."""
    lo = -math.inf if start is None else start
    hi = math.inf if end is None else end

    def cut(t, *values):
        if t is None:
            return (None, *(None for _ in values))
        sel = (t >= lo) & (t <= hi)
        return (t[sel], *(v[sel] for v in values))

    t, x, y, phi = cut(series.t, series.x, series.y, series.phi)
    bt, bi = cut(series.brake_t, series.brake_impulse)
    out = RunSeries(series.source, t, x, y, phi, bt, bi, run_start=series.run_start)
    out.contact_t, out.in_contact = cut(series.contact_t, series.in_contact)
    out.omega_t, out.omega = cut(series.omega_t, series.omega)
    out.torque_t, out.torque = cut(series.torque_t, series.torque)
    return out


def report_entry(run: Run, figures: GaitFigures) -> dict:
    entry = {'name': run.path.stem, 'bag': str(run.path)}
    data = figures.as_dict()
    strides = data.pop('strides')
    entry.update(data)
    entry.update({f'stride_{k}': v for k, v in strides.items()})
    entry['salvaged'] = run.salvage is not None and bool(run.salvage.get('truncated'))
    entry['salvage'] = run.salvage
    if run.salvage:
        entry['salvage_bytes_lost'] = run.salvage.get('bytes_lost')
        entry['salvage_messages_lost_estimate'] = run.salvage.get('messages_lost_estimate')
    entry['messages'] = {name: len(t) for name, t in run.topics.items()}
    entry['run_parameters'] = run.parameters
    return entry


def _json_safe(value):
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_safe(v) for v in value]
    if isinstance(value, np.generic):
        return _json_safe(value.item())
    return value


def write_report(entries, out: pathlib.Path, window: float) -> tuple[pathlib.Path, pathlib.Path]:
    out.mkdir(parents=True, exist_ok=True)
    json_path, csv_path = out / 'report.json', out / 'report.csv'
    json_path.write_text(
        json.dumps(_json_safe({'window': window, 'bags': entries}), indent=2, allow_nan=False)
    )
    with open(csv_path, 'w', newline='') as f:
        writer = csv.DictWriter(f, fieldnames=CSV_FIELDS, extrasaction='ignore')
        writer.writeheader()
        for entry in entries:
            writer.writerow({k: _csv_value(entry.get(k)) for k in CSV_FIELDS})
    return json_path, csv_path


def _csv_value(value):
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return ''
    if isinstance(value, float):
        return f'{value:.10g}'
    return value


def summary_line(entry: dict) -> str:
    def f(key, fmt):
        value = entry.get(key)
        return (
            fmt.format(value) if isinstance(value, int | float) and math.isfinite(value) else '-'
        )

    line = (
        f'{entry["name"]}: speed {f("speed", "{:.3f}")} m/s, dζ/x '
        f'{f("impulse_per_distance", "{:.4f}")} N·m·s/m (cube ε=0 '
        f'{f("cube_impulse_per_distance", "{:.3f}")}, ε=0.87 '
        f'{f("cube_impulse_per_distance_087", "{:.3f}")}), {f("hop_frequency", "{:.2f}")} Hz, '
        f'period {f("period", "{:.3f}")} s, {entry["gait"]}, {entry["hops"]} hops in '
        f'{f("window", "{:.1f}")} s [{entry["source"]}]'
    )
    if entry.get('resets'):
        parts = ', '.join(
            f'{s["start"]:.1f}-{s["end"]:.1f} s: {s["distance"]:.3f} m' for s in entry['segments']
        )
        line += (
            f'; split at {entry["resets"]} ~/reset(s) into {len(entry["segments"])} segments '
            f'({parts}), distance = travel within them'
        )
    if entry.get('salvaged'):
        line += f' (salvaged: {describe_salvage(entry["salvage"])})'
    return line


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog='analyze', description='Gait figures, report and plots of Robbit bags (MCAP).'
    )
    parser.add_argument(
        'bags', nargs='+', metavar='BAG', help='.mcap files or bag directories (split runs)'
    )
    parser.add_argument('--out', required=True, type=pathlib.Path, help='output directory')
    parser.add_argument('--window', type=float, default=DEFAULT_WINDOW, help='window [s]')
    parser.add_argument(
        '--salvage', action='store_true', help='read truncated bags (every complete message)'
    )
    parser.add_argument('--no-plots', action='store_true', help='only report.json/report.csv')
    parser.add_argument('--start', type=float, help='analyse from this sim time [s]')
    parser.add_argument('--end', type=float, help='analyse up to this sim time [s]')
    args = parser.parse_args(argv)
    if not args.window > 0:
        parser.error('--window must be > 0')
    for name in ('start', 'end'):
        value = getattr(args, name)
        if value is not None and not (math.isfinite(value) and value >= 0):
            parser.error(f'--{name} must be a time >= 0 [s]')
    if args.start is not None and args.end is not None and args.end <= args.start:
        parser.error('--end must be after --start')

    entries, failures, plotted = [], [], []
    for bag in args.bags:
        try:
            entry, series, figures, cube = analyze_bag(
                bag, window=args.window, salvage=args.salvage, start=args.start, end=args.end
            )
        except BagError as error:
            failures.append(str(error))
            print(f'analyze: {error}', file=sys.stderr)
            continue
        entries.append(entry)
        plotted.append((entry, series, figures, cube))
        print(summary_line(entry))
    if entries:
        json_path, csv_path = write_report(entries, args.out, args.window)
        if not args.no_plots:
            from robbit_analysis import plots

            names = set()
            for entry, series, figures, _cube in plotted:
                name = entry['name']
                while name in names:
                    name += '_'
                names.add(name)
                span = series.t[-1] - series.t[0] if len(series.t) else 0.0
                if span > LONG_RUN:  # 600 hops make a wall of lines: rolling figures + zoom
                    plots.plot_rolling(series, args.out / f'{name}_rolling.png', name, args.window)
                    zoom = plots.zoom_window(series)
                    plots.plot_timeseries(
                        series, figures, args.out / f'{name}_timeseries.png', name, zoom
                    )
                else:
                    plots.plot_timeseries(
                        series, figures, args.out / f'{name}_timeseries.png', name
                    )
                plots.plot_cycles(series, figures, args.out / f'{name}_cycles.png')
            plots.plot_speed_vs_impulse(
                entries, args.out / 'speed_vs_impulse_per_distance.png', plotted[0][3]
            )
        print(
            f'report: {json_path} {csv_path}' + ('' if args.no_plots else f'; plots in {args.out}')
        )
    return 1 if failures else 0


if __name__ == '__main__':
    sys.exit(main())
