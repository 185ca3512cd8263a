"""PNG plots of Robbit runs (matplotlib, Agg backend; no display needed).

- ``plot_timeseries``: one run's x, height y, φ, ω_rel and torque against time, brake events
  as vertical lines, the metrics window shaded;
- ``plot_cycles``: paper Fig 11 style, x (relative to the stride start), y and φ over the
  cycle progress [%] of consecutive hops (brake to brake) after the transient;
- ``plot_rolling`` (long runs): rolling speed, dζ/x and stride over the whole run, so a
  300 s run is readable (its time series is then drawn as a zoom of a few cycles,
  ``zoom_window``);
- ``plot_speed_vs_impulse``: paper Fig 7/12 style, speed against impulse per distance, one
  dot per bag, with the cube lines of eq 21 (ε = 0 solid, ε = 0.87 dashed).
"""

from __future__ import annotations

import math

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt
import numpy as np

from robbit_analysis.metrics import CubeParams, cycle_segments
from robbit_analysis.theory.cube import cube_impulse_per_distance


def plot_timeseries(series, figures, path, title: str = '', zoom=None) -> None:
    """series: analyze.RunSeries; figures: metrics.GaitFigures; zoom: (t0, t1) [s] to draw
    only that span (a few cycles of a long run), None for the whole run."""
    rows = [
        ('x [m]', series.t, series.x),
        ('height y [m]', series.t, series.y),
        ('φ [rad]', series.t, series.phi),
        ('ω_rel [rad/s]', series.omega_t, series.omega),
        ('torque [N·m]', series.torque_t, series.torque),
    ]
    fig, axes = plt.subplots(len(rows), 1, sharex=True, figsize=(10, 9), constrained_layout=True)
    for ax, (label, t, values) in zip(axes, rows):
        if t is not None and zoom is not None:
            sel = (t >= zoom[0]) & (t <= zoom[1])
            t, values = t[sel], values[sel]
        if t is not None and len(t):
            ax.plot(*_with_gaps(t, values), lw=0.8, color='black')
        else:
            ax.text(0.5, 0.5, 'not recorded', transform=ax.transAxes, ha='center', va='center')
        ax.set_ylabel(label)
        brakes = series.brake_t
        if zoom is not None:
            brakes = brakes[(brakes >= zoom[0]) & (brakes <= zoom[1])]
        for tb in brakes:
            ax.axvline(tb, color='tab:red', lw=0.5, alpha=0.5)
        if math.isfinite(figures.window_start):
            ax.axvspan(figures.window_start, figures.window_end, color='tab:blue', alpha=0.06)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel('time [s] (red: brake events, shaded: metrics window)')
    if zoom is not None:
        axes[-1].set_xlim(*zoom)
        axes[0].set_title(
            f'{title or series.source}: zoom on {zoom[1] - zoom[0]:.1f} s '
            f'(whole run: rolling plot)'
        )
    else:
        axes[0].set_title(title or f'{series.source} trajectory')
    fig.savefig(path, dpi=110)
    plt.close(fig)


def zoom_window(series, cycles: int = 6) -> tuple[float, float]:
    """(t0, t1) [s] of the last `cycles` brake-to-brake strides (the last 3 s without brakes)."""
    t_end = float(series.t[-1])
    brakes = np.sort(np.asarray(series.brake_t, dtype=float))
    if len(brakes) > cycles:
        return float(brakes[-cycles - 1]), float(brakes[-1])
    return max(float(series.t[0]), t_end - 3.0), t_end


def rolling_figures(series, window: float, step: float | None = None) -> dict:
    """Sliding-window figures over the run: {'t': window ends [s], 'speed' [m/s],
    'impulse_per_distance' [N·m·s/m], 'stride' [s] (mean brake interval in the window)}."""
    t = np.asarray(series.t, dtype=float)
    x = np.asarray(series.x, dtype=float)
    step = step or max(window / 10.0, 0.1)
    ends = np.arange(t[0] + window, t[-1] + 1e-9, step)
    if len(ends) == 0:
        ends = np.array([t[-1]])
    starts = np.maximum(ends - window, t[0])
    distance = np.interp(ends, t, x) - np.interp(starts, t, x)
    span = ends - starts
    brake_t = np.sort(np.asarray(series.brake_t, dtype=float))
    impulse = np.asarray(series.brake_impulse, dtype=float)[np.argsort(series.brake_t)]
    cumulative = np.concatenate([[0.0], np.cumsum(impulse)])
    lo = np.searchsorted(brake_t, starts, side='right')
    hi = np.searchsorted(brake_t, ends, side='right')
    dzeta = cumulative[hi] - cumulative[lo]
    count = hi - lo
    with np.errstate(divide='ignore', invalid='ignore'):
        speed = distance / span
        ipd = np.where(distance > 0, dzeta / distance, np.nan)
        first = brake_t[np.clip(lo, 0, max(len(brake_t) - 1, 0))] if len(brake_t) else ends
        last = brake_t[np.clip(hi - 1, 0, max(len(brake_t) - 1, 0))] if len(brake_t) else ends
        stride = np.where(count >= 2, (last - first) / np.maximum(count - 1, 1), np.nan)
    return {'t': ends, 'speed': speed, 'impulse_per_distance': ipd, 'stride': stride}


def plot_rolling(series, path, title: str = '', window: float = 10.0) -> None:
    """A long run at a glance: rolling speed, dζ/x and stride, and x, against time."""
    rolling = rolling_figures(series, window)
    rows = [
        ('x [m]', series.t, series.x),
        (f'speed [m/s]\n({window:g} s window)', rolling['t'], rolling['speed']),
        ('dζ/x [N·m·s/m]', rolling['t'], rolling['impulse_per_distance']),
        ('stride [s]', rolling['t'], rolling['stride']),
    ]
    fig, axes = plt.subplots(len(rows), 1, sharex=True, figsize=(10, 8), constrained_layout=True)
    for ax, (label, t, values) in zip(axes, rows):
        ax.plot(*_with_gaps(t, values), lw=1.0, color='black')
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        ax.ticklabel_format(axis='y', useOffset=False)
        finite = np.asarray(values, dtype=float)
        finite = finite[np.isfinite(finite)]
        if len(finite) and np.ptp(finite) < 1e-3 * max(abs(finite.mean()), 1e-9):
            mid = float(finite.mean())  # a steady figure: show it flat, not its rounding noise
            ax.set_ylim(mid - 0.05 * abs(mid) - 1e-9, mid + 0.05 * abs(mid) + 1e-9)
    axes[-1].set_xlabel(f'time [s] (window ends; {len(series.brake_t)} brakes)')
    span = series.t[-1] - series.t[0]
    axes[0].set_title(f'{title or series.source}: {span:.0f} s, rolling figures')
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_cycles(series, figures, path, title: str = '', count: int = 10) -> None:
    """Consecutive hops over the cycle progress, after the transient (Fig 11)."""
    step = 2 if figures.gait == 'period-2' else 1  # one control cycle holds two hops
    first = figures.transient_hops if figures.gait in ('period-1', 'period-2') else 0
    if len(series.brake_t):  # the last `count` cycles after the transient
        first = max(first, len(series.brake_t) - 1 - step * count)
    segments = cycle_segments(
        series.t,
        {'x': series.x, 'y': series.y, 'phi': series.phi},
        series.brake_t,
        first,
        count,
        step,
    )
    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(7, 8), constrained_layout=True)
    labels = {'x': 'x − x(brake) [m]', 'y': 'y [m]', 'phi': 'φ [rad]'}
    for ax, name in zip(axes, ('x', 'y', 'phi')):
        for seg in segments:
            ax.plot(seg['progress'], seg[name], color='black', lw=0.8, alpha=0.7)
        if not segments:
            ax.text(0.5, 0.5, 'fewer than two brakes', transform=ax.transAxes, ha='center')
        ax.set_ylabel(labels[name])
        ax.grid(alpha=0.3)
    span = 'brake to brake to brake' if step == 2 else 'brake to brake'
    axes[-1].set_xlabel(f'cycle progress [%] ({span})')
    axes[0].set_title(title or f'{len(segments)} consecutive control cycles ({figures.gait})')
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_speed_vs_impulse(entries, path, cube: CubeParams | None = None) -> None:
    """entries: dicts with speed, impulse_per_distance, name (report rows)."""
    cube = cube or CubeParams()
    fig, ax = plt.subplots(figsize=(7, 5), constrained_layout=True)
    points = [
        (e['impulse_per_distance'], e['speed'], e.get('name', ''))
        for e in entries
        if _finite(e.get('impulse_per_distance')) and _finite(e.get('speed')) and e['speed'] > 0
    ]
    speeds = np.linspace(0.05, max([0.8] + [1.3 * p[1] for p in points]), 200)
    for eps, style in ((0.0, '-'), (0.87, '--')):
        ipd = cube_impulse_per_distance(
            speeds,
            lever=cube.lever,
            mass=cube.mass,
            inertia=cube.body_inertia,
            gravity=cube.gravity,
            restitution=eps,
        )
        ax.plot(ipd, speeds, style, color='tab:blue', label=f'cube, eq 21, ε = {eps:g}')
    for ipd, speed, name in points:
        ax.plot(ipd, speed, 'o', color='black')
        if len(points) <= 12:
            ax.annotate(name, (ipd, speed), fontsize=7, xytext=(3, 3), textcoords='offset points')
    ax.set_xscale('log')
    ax.set_xlabel('impulse per travelled distance dζ/x [N·m·s/m]')
    ax.set_ylabel('speed [m/s]')
    ax.set_title(f'{len(points)} run(s) against the impulse-actuated cube')
    ax.grid(alpha=0.3, which='both')
    ax.legend()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _with_gaps(t, values):
    """Break the line where samples are missing (gaps over 5 median sample periods)."""
    t, values = np.asarray(t, dtype=float), np.asarray(values, dtype=float)
    if len(t) < 3:
        return t, values
    dt = np.diff(t)
    gaps = np.nonzero(dt > 5 * np.median(dt))[0] + 1
    return np.insert(t, gaps, np.nan), np.insert(values, gaps, np.nan)


def _finite(value) -> bool:
    return isinstance(value, int | float) and math.isfinite(value)
