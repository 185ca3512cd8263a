"""PNG plots of Robbit runs (matplotlib, Agg backend; no display needed).

- ``plot_timeseries``: one run's x, height y, φ, ω_rel and torque against time, brake events
  as vertical lines, the metrics window shaded;
- ``plot_cycles``: paper Fig 11 style, x (relative to the stride start), y and φ over the
  cycle progress [%] of consecutive hops (brake to brake) after the transient;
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


def plot_timeseries(series, figures, path, title: str = '') -> None:
    """series: analyze.RunSeries; figures: metrics.GaitFigures."""
    rows = [
        ('x [m]', series.t, series.x),
        ('height y [m]', series.t, series.y),
        ('φ [rad]', series.t, series.phi),
        ('ω_rel [rad/s]', series.omega_t, series.omega),
        ('torque [N·m]', series.torque_t, series.torque),
    ]
    fig, axes = plt.subplots(len(rows), 1, sharex=True, figsize=(10, 9), constrained_layout=True)
    for ax, (label, t, values) in zip(axes, rows):
        if t is not None and len(t):
            ax.plot(*_with_gaps(t, values), lw=0.8, color='black')
        else:
            ax.text(0.5, 0.5, 'not recorded', transform=ax.transAxes, ha='center', va='center')
        ax.set_ylabel(label)
        for tb in series.brake_t:
            ax.axvline(tb, color='tab:red', lw=0.5, alpha=0.5)
        if math.isfinite(figures.window_start):
            ax.axvspan(figures.window_start, figures.window_end, color='tab:blue', alpha=0.06)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel('time [s] (red: brake events, shaded: metrics window)')
    axes[0].set_title(title or f'{series.source} trajectory')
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
