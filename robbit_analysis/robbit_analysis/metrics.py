"""Gait metrics of a Robbit run (docs/analysis.md), shared by the offline analysis and the node.

ROS-free. Inputs are arrays: the CoM trajectory (times [s], x [m], height y [m], body angle
φ [rad]) and the brake events (times [s], impulses dζ [N·m·s]); optionally contact flags.

Definitions (docs/analysis.md):

- window: the last ``window`` seconds (default 10) before the window end ``t_end`` (the last
  trajectory sample, or the last one at or before a given end); shorter runs use all of it and
  report the length actually covered;
- speed = Δx/Δt of the CoM over the window, x interpolated at the window start;
- impulse per distance dζ/x = Σ dζ of the brake events in the window / Δx [N·m·s/m];
  an event belongs to the window when t_start < t ≤ t_end (half open, so a periodic gait whose
  period divides the window counts each hop once);
- hop frequency = brakes in the window / window length [Hz];
- stride = interval between consecutive brakes; period = mean stride of the strides between
  brakes in the window;
- gait, from the last ``GAIT_STRIDES`` strides of the window: 'period-1' when every stride is
  within 2 % of their mean, 'period-2' when the even and the odd strides each are (and period-1
  fails), 'irregular' otherwise, 'none' with fewer than 3 strides;
- resets: the sim's ``~/reset`` puts the robot back at rest at its start pose; x then jumps by
  more than the robot can roll (> RESET_JUMP and > RESET_SPEED · Δt between two samples). The
  run is split there into segments: the window's Δx is the sum of the travel within segments
  (never across a jump), strides spanning a reset are left out, and each segment's distance is
  reported (``resets``, ``segments``);
- first_brake_time: first brake − run start (first trajectory sample);
- transient: the steady tail is the longest run of final strides that matches the gait pattern
  (2 %); transient_length = its first brake's time − run start, transient_hops = brakes before;
- flight fraction: share of window samples without ground contact (RobotState.in_contact, or
  from mocap the contact gap g = y + a cos φ − R > 1 mm, eq 10);
- cube comparison: eq 21 at the run's speed with l = 2(R − a), α = π/4, ε = 0 and 0.87
  (theory/cube.py).
"""

from __future__ import annotations

from collections import deque
from dataclasses import asdict, dataclass, field
import itertools
import math

import numpy as np

from robbit_analysis.theory.cube import (
    CUBE_RESTITUTION_LINES,
    cube_impulse_per_distance,
    cube_lever,
)
from robbit_common import robot

DEFAULT_WINDOW = 10.0  # [s]
GAIT_TOLERANCE = 0.02  # relative stride tolerance of the gait classes
GAIT_STRIDES = 8  # strides looked at for the gait class
CONTACT_GAP = 1e-3  # [m] mocap gap above which the disc counts as in flight
RESET_JUMP = 0.05  # [m] a jump of x between two samples beyond this (and RESET_SPEED)...
RESET_SPEED = 2.0  # [m/s] ...is a ~/reset, not travel (the robot rolls < 1 m/s)


@dataclass(frozen=True)
class CubeParams:
    """The robot parameters eq 21 needs (paper Table I defaults, mass_model 'total')."""

    radius: float = robot.RADIUS
    eccentricity: float = robot.ECCENTRICITY
    mass: float = robot.BODY_MASS + robot.FLYWHEEL_MASS
    body_inertia: float = robot.BODY_INERTIA
    gravity: float = robot.GRAVITY

    @classmethod
    def from_run_parameters(cls, parameters: dict) -> CubeParams:
        """Pick radius, eccentricity, masses, body_inertia, gravity from any node's parameters."""
        found: dict = {}

        def visit(node):
            if isinstance(node, dict):
                for key, value in node.items():
                    if isinstance(value, dict):
                        visit(value)
                    elif key not in found:
                        found[key] = value

        visit(parameters or {})
        values = {}
        for key in ('radius', 'eccentricity', 'body_inertia', 'gravity'):
            if isinstance(found.get(key), int | float) and not isinstance(found[key], bool):
                values[key] = float(found[key])
        body = found.get('body_mass', robot.BODY_MASS)
        flywheel = found.get('flywheel_mass', robot.FLYWHEEL_MASS)
        if isinstance(body, int | float) and isinstance(flywheel, int | float):
            values['mass'] = float(body) + (
                0.0 if found.get('mass_model') == 'body' else float(flywheel)
            )
        return cls(**values)

    @property
    def lever(self) -> float:
        return cube_lever(self.radius, self.eccentricity)


@dataclass
class StrideStats:
    count: int = 0
    mean: float = math.nan
    std: float = math.nan
    min: float = math.nan
    max: float = math.nan
    cv: float = math.nan  # std / mean


@dataclass
class GaitFigures:
    """The figures of one window (SI units; NaN where undefined)."""

    speed: float = math.nan  # [m/s]
    impulse_per_distance: float = math.nan  # [N·m·s/m]
    hop_frequency: float = math.nan  # [Hz]
    period: float = math.nan  # [s]
    gait: str = 'none'
    hops: int = 0  # brakes in the window
    window: float = 0.0  # [s] actually covered
    window_start: float = math.nan  # [s]
    window_end: float = math.nan  # [s]
    distance: float = math.nan  # [m] Δx in the window
    impulse: float = 0.0  # [N·m·s] Σ dζ in the window
    total_hops: int = 0
    first_brake_time: float = math.nan  # [s] from the run start
    transient_length: float = math.nan  # [s] from the run start
    transient_hops: int = 0
    flight_fraction: float = math.nan
    strides: StrideStats = field(default_factory=StrideStats)
    cube_impulse_per_distance: float = math.nan  # eq 21, ε = 0
    cube_impulse_per_distance_087: float = math.nan  # eq 21, ε = 0.87
    source: str = ''  # 'mocap' or 'sim' (which trajectory)
    resets: int = 0  # ~/reset jumps found in the run (up to the window end)
    # one {start, end [s], distance [m]} per part of the run between resets
    segments: list = field(default_factory=list)

    def as_dict(self) -> dict:
        return asdict(self)


def _steps_within(values: np.ndarray, tolerance: float) -> bool:
    mean = float(np.mean(values))
    return mean > 0 and bool(np.all(np.abs(values - mean) <= tolerance * mean))


def classify_gait(strides, tolerance: float = GAIT_TOLERANCE) -> str:
    """'period-1', 'period-2', 'irregular' or 'none' (fewer than 3 strides)."""
    strides = np.asarray(strides, dtype=float)
    if len(strides) < 3:
        return 'none'
    if _steps_within(strides, tolerance):
        return 'period-1'
    if (
        len(strides) >= 4
        and _steps_within(strides[::2], tolerance)
        and _steps_within(strides[1::2], tolerance)
    ):
        return 'period-2'
    return 'irregular'


def steady_tail(strides, gait: str, tolerance: float = GAIT_TOLERANCE) -> int:
    """Index of the first stride of the longest final run that matches the gait pattern."""
    strides = np.asarray(strides, dtype=float)
    n = len(strides)
    # The reference is the median of the last strides, robust to transient strides among them.
    last = strides[-GAIT_STRIDES:][::-1]
    if gait == 'period-1':
        pattern = [float(np.median(last))]
    elif gait == 'period-2':
        # pattern[j % 2] is the stride expected at index n-1-j (alternating from the end).
        pattern = [float(np.median(last[0::2])), float(np.median(last[1::2]))]
    else:
        return n
    first = n
    for back in range(n):
        expected = pattern[back % len(pattern)]
        if abs(strides[n - 1 - back] - expected) > tolerance * expected:
            break
        first = n - 1 - back
    return first


def is_reset_jump(dx, dt):
    """True where a step dx [m] of x over dt [s] is a ~/reset, not travel (arrays or floats)."""
    return np.abs(dx) > np.maximum(RESET_JUMP, RESET_SPEED * np.abs(dt))


def travelled(t, x) -> tuple[np.ndarray, np.ndarray]:
    """(x with every reset jump taken out, the indices i where sample i starts a segment)."""
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    if len(x) < 2:
        return x, np.zeros(0, dtype=int)
    steps = np.diff(x)
    jumps = np.flatnonzero(is_reset_jump(steps, np.diff(t)))
    if not len(jumps):
        return x, jumps
    steps[jumps] = 0.0
    # A reset can take two samples (mocap: one pose between the old and the new place, each
    # step a jump): consecutive jump steps are one reset, its segment starts after the last.
    last_of_run = np.append(np.diff(jumps) > 1, True)
    return np.concatenate(([x[0]], x[0] + np.cumsum(steps))), jumps[last_of_run] + 1


def segments_of(t, x, starts) -> list[dict]:
    """Start, end [s] and distance [m] of each part of a run between resets."""
    bounds = [0, *(int(i) for i in starts), len(t)]
    return [
        {'start': float(t[a]), 'end': float(t[b - 1]), 'distance': float(x[b - 1] - x[a])}
        for a, b in itertools.pairwise(bounds)
        if b > a
    ]


@dataclass(frozen=True)
class WindowFigures:
    """The figures of one window that every gait summary shares (SI units; NaN where undefined)."""

    speed: float  # [m/s]
    impulse_per_distance: float  # [N·m·s/m]
    hop_frequency: float  # [Hz]
    period: float  # [s]
    gait: str
    hops: int
    impulse: float  # [N·m·s]


def window_figures(distance: float, covered: float, impulses, strides) -> WindowFigures:
    """Speed, dζ/x, hop frequency, period and gait of one window (docs/analysis.md).

    :param distance: Δx of the CoM in the window [m]
    :param covered: the window's length [s], > 0
    :param impulses: dζ of the brakes in the window [N·m·s]
    :param strides: brake-to-brake intervals of the window [s] (the gait's last GAIT_STRIDES)
    """
    impulses = np.asarray(impulses, dtype=float)
    strides = np.asarray(strides, dtype=float)
    impulse = float(np.sum(impulses))
    return WindowFigures(
        speed=distance / covered,
        impulse_per_distance=impulse / distance if distance != 0 else math.nan,
        hop_frequency=len(impulses) / covered,
        period=float(np.mean(strides)) if len(strides) else math.nan,
        gait=classify_gait(strides[-GAIT_STRIDES:]),
        hops=len(impulses),
        impulse=impulse,
    )


def _interp(t, values, at):
    return float(np.interp(at, t, values))


def compute_gait_figures(
    t,
    x,
    brake_t,
    brake_impulse,
    *,
    window: float = DEFAULT_WINDOW,
    t_end: float | None = None,
    run_start: float | None = None,
    y=None,
    phi=None,
    contact_t=None,
    in_contact=None,
    cube: CubeParams | None = None,
    source: str = '',
) -> GaitFigures:
    """All figures of docs/analysis.md for one run (times [s], x [m], impulses [N·m·s])."""
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    brake_t = np.asarray(brake_t, dtype=float)
    brake_impulse = np.asarray(brake_impulse, dtype=float)
    cube = cube or CubeParams()
    figures = GaitFigures(source=source)
    if t_end is not None:
        keep = t <= t_end
        t, x = t[keep], x[keep]
        if y is not None:
            y = np.asarray(y, dtype=float)[keep]
        if phi is not None:
            phi = np.asarray(phi, dtype=float)[keep]
        keep_b = brake_t <= t_end
        brake_t, brake_impulse = brake_t[keep_b], brake_impulse[keep_b]
    order = np.argsort(brake_t, kind='stable')
    brake_t, brake_impulse = brake_t[order], brake_impulse[order]
    if len(t) < 2:
        return figures
    start = t[0] if run_start is None else float(run_start)
    end = float(t[-1])
    w_start = max(float(t[0]), end - window)
    covered = end - w_start
    figures.window, figures.window_start, figures.window_end = covered, w_start, end
    travel, starts = travelled(t, x)
    figures.resets = len(starts)
    figures.segments = segments_of(t, travel, starts) if len(starts) else []
    x = travel  # Δx below is the travel within segments, never a reset's jump
    figures.total_hops = len(brake_t)
    if len(brake_t):
        figures.first_brake_time = float(brake_t[0] - start)
    if covered <= 0:
        return figures
    dx = _interp(t, x, end) - _interp(t, x, w_start)
    in_window = (brake_t > w_start) & (brake_t <= end)
    window_strides = np.diff(brake_t[in_window])
    if len(starts):  # a stride across a reset is no stride of the gait
        reset_t = t[starts]
        crossing = np.searchsorted(reset_t, brake_t[in_window], side='left')
        window_strides = window_strides[np.diff(crossing) == 0]
    core = window_figures(dx, covered, brake_impulse[in_window], window_strides)
    figures.distance = dx
    for name in ('speed', 'impulse_per_distance', 'hop_frequency', 'period', 'gait', 'hops'):
        setattr(figures, name, getattr(core, name))
    figures.impulse = core.impulse
    if len(window_strides):
        figures.strides = StrideStats(
            count=len(window_strides),
            mean=figures.period,
            std=float(np.std(window_strides)),
            min=float(np.min(window_strides)),
            max=float(np.max(window_strides)),
            cv=float(np.std(window_strides) / figures.period) if figures.period else math.nan,
        )
    all_strides = np.diff(brake_t)
    if figures.gait in ('period-1', 'period-2'):
        first = steady_tail(all_strides, figures.gait)
        figures.transient_hops = first
        figures.transient_length = float(brake_t[first] - start)

    figures.flight_fraction = flight_fraction(
        w_start, end, t=t, y=y, phi=phi, contact_t=contact_t, in_contact=in_contact, cube=cube
    )
    if figures.speed > 0:
        lines = [
            float(
                cube_impulse_per_distance(
                    figures.speed,
                    lever=cube.lever,
                    mass=cube.mass,
                    inertia=cube.body_inertia,
                    gravity=cube.gravity,
                    restitution=eps,
                )
            )
            for eps in CUBE_RESTITUTION_LINES
        ]
        figures.cube_impulse_per_distance, figures.cube_impulse_per_distance_087 = lines
    return figures


def flight_fraction(
    w_start,
    end,
    *,
    t=None,
    y=None,
    phi=None,
    contact_t=None,
    in_contact=None,
    cube: CubeParams | None = None,
) -> float:
    """Share of the window's samples off the ground (contact flags, else the mocap gap)."""
    if contact_t is not None and in_contact is not None and len(contact_t):
        contact_t = np.asarray(contact_t, dtype=float)
        sel = (contact_t > w_start) & (contact_t <= end)
        if np.any(sel):
            return float(1.0 - np.mean(np.asarray(in_contact, dtype=bool)[sel]))
    if t is not None and y is not None and phi is not None and len(t):
        cube = cube or CubeParams()
        sel = (t > w_start) & (t <= end)
        if np.any(sel):
            gap = np.asarray(y)[sel] + cube.eccentricity * np.cos(np.asarray(phi)[sel])
            gap -= cube.radius
            return float(np.mean(gap > CONTACT_GAP))
    return math.nan


def cycle_segments(t, values: dict, brake_t, first: int = 0, count: int = 10, step: int = 1):
    """Per control cycle (brake k to k+step: step 2 for a period-2 gait) from brake `first`,
    at most `count` cycles: the cycle progress [%] and each series, x made relative to its
    value at the cycle's first brake (Fig 11)."""
    t = np.asarray(t, dtype=float)
    brake_t = np.sort(np.asarray(brake_t, dtype=float))
    segments = []
    for k in range(first, len(brake_t) - step, step):
        if len(segments) >= count:
            break
        t0, t1 = brake_t[k], brake_t[k + step]
        sel = (t >= t0) & (t <= t1)
        if np.count_nonzero(sel) < 2:
            continue
        seg = {'progress': 100.0 * (t[sel] - t0) / (t1 - t0)}
        for name, series in values.items():
            series = np.asarray(series, dtype=float)[sel]
            seg[name] = series - series[0] if name == 'x' else series
        segments.append(seg)
    return segments


class OnlineGaitMetrics:
    """The same figures over a sliding window of live samples (the gait_metrics node)."""

    def __init__(
        self,
        window: float = DEFAULT_WINDOW,
        cube: CubeParams | None = None,
        keep: float | None = None,
    ):
        self.window = float(window)
        self.cube = cube or CubeParams()
        self.keep = float(keep if keep is not None else window + 2.0)  # [s] of samples kept
        self.samples: deque = deque()  # (t, x, y, phi)
        self.contacts: deque = deque()  # (t, in_contact)
        self.brakes: list[tuple[float, float]] = []  # all (t, dζ): strides need the history
        self.run_start: float | None = None
        self._brake_keys: set = set()

    def add_sample(self, t: float, x: float, y: float = math.nan, phi: float = math.nan):
        if self.run_start is None:
            self.run_start = t
        if self.samples and t <= self.samples[-1][0]:
            return  # duplicates or reordering of a best-effort stream: keep time increasing
        self.samples.append((t, x, y, phi))
        while self.samples and self.samples[0][0] < t - self.keep:
            self.samples.popleft()

    def add_contact(self, t: float, in_contact: bool):
        self.contacts.append((t, bool(in_contact)))
        while self.contacts and self.contacts[0][0] < t - self.keep:
            self.contacts.popleft()

    def add_brake(self, t: float, impulse: float, hop: int | None = None):
        key = (t, hop)
        if key in self._brake_keys:  # transient-local replays after a reconnect
            return
        self._brake_keys.add(key)
        self.brakes.append((t, impulse))

    def figures(self, t_end: float | None = None, source: str = '') -> GaitFigures:
        if not self.samples:
            return GaitFigures(source=source)
        s = np.array(self.samples, dtype=float)
        b = np.array(self.brakes, dtype=float).reshape(-1, 2)
        c = np.array(self.contacts, dtype=float).reshape(-1, 2)
        return compute_gait_figures(
            s[:, 0],
            s[:, 1],
            b[:, 0],
            b[:, 1],
            window=self.window,
            t_end=t_end,
            run_start=self.run_start,
            y=s[:, 2],
            phi=s[:, 3],
            contact_t=c[:, 0] if len(c) else None,
            in_contact=c[:, 1] if len(c) else None,
            cube=self.cube,
            source=source,
        )
