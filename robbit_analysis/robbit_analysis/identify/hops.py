"""Hops of a recording: the brake locks seen on the encoder, and the segments fitted one by one.

ROS-free. The identification fits hop by hop (multiple shooting): each *segment* starts in the
stance shortly before a lock (``LEAD`` s, the robot rolling and charging), runs through the
lock, the hop, the landing and the next stance, and ends ``LEAD`` s before the next lock. Its
initial state is fitted with the physical parameters, so a gait that never repeats (most
controls) does not make one long simulation drift from the data.

The lock instant comes from the encoder: the flywheel's speed relative to the body drops to
~0 within one sample (the plate catches it), so the lock lies in the sample interval where the
count increments collapse, at the point the counts stop (a 500-line encoder at 59 rad/s moves
one count in 22 µs: the instant is known to a few tens of µs).

The motor current the torque comes from is rebuilt per control period from the EPOS2
feedback: a first-order current loop (``epos2.current_time_constant``) that reached i1 at the
end of a period from i0 at its start had the setpoint (i1 − i0·e)/(1 − e), e = exp(−T/τ);
where a ``hw/motor/command`` value sent just before lies within a few mA, that exact value is
taken.
"""

from __future__ import annotations

from dataclasses import dataclass
import itertools
import math

import numpy as np

from .recording import Recording, RecordingError

LEAD = 0.03  # [s] a segment starts this long before its lock
SETTLE = 0.015  # [s] the lock's segment ends this long after the landing
MIN_PIECE = 0.03  # [s] a stance shorter than this stays in the lock's segment
MIN_FLIGHT_PIECE = 0.015  # [s] a hop is cut in mid-flight when each half is this long
LIFT_GAP = 0.002  # [m] the gap seen in the poses that counts as a hop
LAND_GAP = 0.001  # [m] ... and as back on the ground
LAND_HOLD = 0.01  # [s] on the ground for this long: landed
MOVING_COUNTS = 3  # counts per sample from which the quantisation errors are independent
SLOW_EVERY = 10  # ... below it, every 10th sample
POSE_WINDOW = 0.016  # [s] half-width of the pose fit that starts each segment's state
SNAP_MA = 3.0  # [mA] a rebuilt setpoint this close to a command sent just before is that one
MIN_LOCK_SPEED = 5.0  # [rad/s] ω_rel before a lock must exceed this


def find_locks(rec: Recording, latch_offset: float) -> np.ndarray:
    """Lock instants [s]: where the encoder's count increments collapse from a spinning
    flywheel to ~0. ``latch_offset``: how long before its stamp a sample's count was latched
    (the sim's EPOS2 model latches one physics step early)."""
    t = rec.enc_t - latch_offset
    theta = rec.theta
    if len(t) < 4:
        return np.zeros(0)
    dt = np.diff(t)
    w = np.diff(theta) / np.where(dt > 0, dt, np.nan)  # speed over (t[k-1], t[k])
    locks = []
    k = 2
    n = len(w)
    while k < n - 1:
        before = w[k - 1]
        if before > MIN_LOCK_SPEED and w[k] < 0.6 * before and w[k + 1] < 0.25 * before:
            # interval k (t[k] .. t[k+1]) holds the lock; the speed just before it, with the
            # charging acceleration
            w_pre = before + 0.5 * (before - w[k - 2])
            advance = theta[k + 1] - theta[k]
            tl = t[k] + min(max(advance / w_pre, 0.0), dt[k])
            locks.append(tl)
            k += 20  # one lock per brake: the flywheel is stopped for a while now
        else:
            k += 1
    return np.asarray(locks)


@dataclass
class Segments:
    """Every segment's data, flat (CSR offsets), in the layout `compiled.shoot_segments` reads.

    Times within a segment are from its start t0 [s]. ``state0`` (nseg, 8) is the starting
    guess of each segment's local parameters (model.LOCAL_NAMES).
    """

    t0: np.ndarray
    steps: np.ndarray  # physics steps to simulate
    current0: np.ndarray  # motor current at t0 [mA]
    sp_off: np.ndarray
    setpoint: np.ndarray  # [mA] per control period
    lock_off: np.ndarray
    lock_t: np.ndarray
    pose_off: np.ndarray
    pose_t: np.ndarray
    pose: np.ndarray  # (3, total) measured x, y, φ
    enc_off: np.ndarray
    enc_step: np.ndarray
    enc_theta: np.ndarray  # measured θ [rad]
    state0: np.ndarray
    locks: np.ndarray  # every lock instant of the recording [s]
    lock_index: np.ndarray  # index into `locks` of each segment's lock
    recording: np.ndarray  # which recording each segment comes from (index)
    stance: np.ndarray  # the segment starts on the ground (local parameters of a stance)
    landing: np.ndarray  # a hop's landing falls in the segment (its touchdown delay is fitted)
    input_source: str = ''

    @property
    def n(self) -> int:
        return len(self.t0)

    def subset(self, keep) -> Segments:
        """The segments ``keep`` (indices, in order) only."""
        keep = np.asarray(keep, np.int64)

        def flat(off, values, axis=-1):
            parts = [np.take(values, np.arange(off[k], off[k + 1]), axis=axis) for k in keep]
            return (
                np.concatenate(parts, axis=axis) if parts else np.take(values, [], axis=axis),
                _offsets([off[k + 1] - off[k] for k in keep]),
            )

        setpoint, sp_off = flat(self.sp_off, self.setpoint)
        lock_t, lock_off = flat(self.lock_off, self.lock_t)
        pose_t, pose_off = flat(self.pose_off, self.pose_t)
        pose, _ = flat(self.pose_off, self.pose, axis=1)
        enc_step, enc_off = flat(self.enc_off, self.enc_step)
        enc_theta, _ = flat(self.enc_off, self.enc_theta)
        return Segments(
            t0=self.t0[keep], steps=self.steps[keep], current0=self.current0[keep],
            sp_off=sp_off, setpoint=setpoint, lock_off=lock_off, lock_t=lock_t,
            pose_off=pose_off, pose_t=pose_t, pose=pose, enc_off=enc_off, enc_step=enc_step,
            enc_theta=enc_theta, state0=self.state0[keep], locks=self.locks,
            lock_index=self.lock_index[keep], recording=self.recording[keep],
            stance=self.stance[keep], landing=self.landing[keep],
            input_source=self.input_source,
        )  # fmt: skip

    @property
    def hops(self) -> int:
        """Hops (locks) whose lock segment is here."""
        return len(np.unique(self.lock_index[np.diff(self.lock_off) > 0]))

    def pose_slice(self, k: int) -> slice:
        return slice(self.pose_off[k], self.pose_off[k + 1])

    def enc_slice(self, k: int) -> slice:
        return slice(self.enc_off[k], self.enc_off[k + 1])


def _offsets(lengths) -> np.ndarray:
    return np.concatenate(([0], np.cumsum(lengths))).astype(np.int64)


def _setpoints(rec: Recording, t0: float, periods: int, period: float, tau: float):
    """Motor current setpoint [mA] of each control period from t0, and the current at t0."""
    t = rec.current_t
    i = rec.current_ma
    k0 = int(np.searchsorted(t, t0 - 0.25 * period))
    if k0 + periods >= len(t) or abs(t[k0] - t0) > 0.25 * period:
        return None, None
    seq = i[k0 : k0 + periods + 1]
    e = math.exp(-period / tau) if tau > 0 else 0.0
    sp = (seq[1:] - e * seq[:-1]) / (1.0 - e)
    if rec.command_t is not None:
        starts = t0 + period * np.arange(periods)
        lo = np.searchsorted(rec.command_t, starts - 0.006)
        hi = np.searchsorted(rec.command_t, starts + 0.001, side='right')
        for p in range(periods):
            if hi[p] > lo[p]:
                candidates = rec.command_ma[lo[p] : hi[p]]
                nearest = candidates[np.argmin(np.abs(candidates - sp[p]))]
                if abs(nearest - sp[p]) <= SNAP_MA:
                    sp[p] = nearest
    return sp, float(seq[0])


def _setpoints_from_torque(rec: Recording, t0: float, periods: int, period: float, delay):
    """Fallback without motor feedback: the torque setpoints [N*m flywheel] as motor current
    [mA] at the configured k_T and gear, applied ``delay`` s after their stamps."""
    if rec.setpoint_t is None:
        return None, None
    kt = rec.sim['epos2.torque_constant'] * rec.sim['physics.gear_ratio'] * 1e-3
    starts = t0 + period * np.arange(periods + 1)
    idx = np.searchsorted(rec.setpoint_t + delay, starts, side='right') - 1
    values = np.where(idx >= 0, rec.setpoint[np.clip(idx, 0, None)], 0.0) / kt
    return values[:periods], float(values[0])


def _pose_guess(rec: Recording, t0: float):
    """(x, y, φ) and their rates at t0 from a quadratic fit of the poses around it."""
    for half in (POSE_WINDOW, 2.5 * POSE_WINDOW):
        lo, hi = np.searchsorted(rec.pose_t, (t0 - half, t0 + half))
        if hi - lo >= 5:
            tt = rec.pose_t[lo:hi] - t0
            coef = np.polyfit(tt, rec.pose[:, lo:hi].T, 2)  # (3, 3): t², t, 1 per coordinate
            return coef[2], coef[1]
    return None, None


def _encoder_guess(t: np.ndarray, theta: np.ndarray, t0: float):
    k = int(np.searchsorted(t, t0))
    if k < 2 or k + 2 >= len(t):
        return None, None
    sl = slice(k - 2, k + 2)
    slope, value = np.polyfit(t[sl] - t0, theta[sl], 1)
    return value, slope


def _segment(rec, t0, t_end, lock_here, enc_time, theta, dt, period, tau, latch_offset,
             extra, steps_per_period, ground):  # fmt: skip
    """One segment's columns (see build_segments), None when its data do not suffice."""
    periods = round((t_end - t0 + extra) / period)
    if rec.current_t is not None:
        sp, i0 = _setpoints(rec, t0, periods, period, tau)
        source = 'hw/motor/feedback current'
    else:
        delay = float(rec.sim.get('identify.torque_delay', 0.0025))
        sp, i0 = _setpoints_from_torque(rec, t0, periods, period, delay)
        source = 'motor/torque_setpoint'
    if sp is None:
        return None
    position, rate = _pose_guess(rec, t0)
    th, th_dot = _encoder_guess(enc_time, theta, t0)
    if position is None or th is None:
        return None
    p_lo, p_hi = np.searchsorted(rec.pose_t, (t0, t_end))
    if p_hi - p_lo < 5:
        return None
    e_lo, e_hi = np.searchsorted(rec.enc_t, (t0 + 0.5 * dt, t_end + 0.5 * dt))
    enc_steps = np.rint((rec.enc_t[e_lo:e_hi] - t0) / dt).astype(np.int64) - round(
        latch_offset / dt
    )
    keep = enc_steps >= 0
    # A count that does not move keeps its quantisation error from sample to sample: while
    # the flywheel turns slowly against the body (the hold after a lock), every SLOW_EVERY-th
    # sample only, or the fit would weigh one error a hundred times.
    counts = rec.enc_counts[e_lo:e_hi]
    moving = np.abs(np.diff(counts, prepend=counts[:1])) >= MOVING_COUNTS
    keep &= moving | (np.arange(len(counts)) % SLOW_EVERY == 0)
    stance = bool(ground.gap(position[1], position[2]) < LAND_GAP)
    local = [position[0], position[1], position[2], rate[0], rate[1], rate[2], th, th_dot, 0.0,
             0.5 * dt]  # fmt: skip
    return {
        't0': t0,
        'steps': periods * steps_per_period,
        'current0': i0,
        'sp': sp,
        'n_sp': len(sp),
        'lock_t': lock_here,
        'n_lock': len(lock_here),
        'pose_t': rec.pose_t[p_lo:p_hi] - t0,
        'pose': rec.pose[:, p_lo:p_hi],
        'n_pose': p_hi - p_lo,
        'enc_step': enc_steps[keep],
        'enc_theta': theta[e_lo:e_hi][keep],
        'n_enc': int(keep.sum()),
        'state0': local,
        'stance': stance,
        'source': source,
    }


class Ground:
    """The rolling height seen in the poses: y ≈ c0 − c1 σ_y(φ) on the ground (σ_y the foot's
    support of the starting model; c0 ≈ 0, c1 ≈ 1 when the model's geometry is right), fitted
    to the lowest poses, so the hops and landings are found whatever the starting geometry."""

    def __init__(self, rec: Recording, shape) -> None:
        self.shape = shape
        phi, y = rec.pose[2], rec.pose[1]
        _sx, sy = shape.support(np.sin(phi), np.cos(phi))
        keep = np.ones(len(y), bool)
        coef = np.array([0.0, 1.0])
        for _ in range(4):  # trim the hops (above the fit) away
            if keep.sum() < 10:
                break
            A = np.column_stack((np.ones(keep.sum()), -sy[keep]))
            coef = np.linalg.lstsq(A, y[keep], rcond=None)[0]
            gap = y - (coef[0] - coef[1] * sy)
            keep = gap < np.quantile(gap[keep], 0.6)
        self.coef = coef

    def gap(self, y, phi):
        _sx, sy = self.shape.support(np.sin(phi), np.cos(phi))
        return y - (self.coef[0] - self.coef[1] * sy)


def _landing(rec: Recording, lock: float, limit: float, ground: Ground) -> float | None:
    """When the robot is back on the ground after the hop of ``lock`` [s], from the poses:
    the first time after the lock, before ``limit``, from which the gap (`Ground`) stays
    under LAND_GAP for LAND_HOLD; None if it never leaves the ground or never lands."""
    lo, hi = np.searchsorted(rec.pose_t, (lock, limit))
    if hi - lo < 5:
        return None
    gap = ground.gap(rec.pose[1, lo:hi], rec.pose[2, lo:hi])
    t = rec.pose_t[lo:hi]
    up = np.flatnonzero(gap > LIFT_GAP)
    if not len(up):
        return None
    down = gap < LAND_GAP
    for i in range(up[0], len(t)):
        if down[i]:
            j = np.searchsorted(t, t[i] + LAND_HOLD)
            if j <= len(t) and down[i:j].all():
                return float(t[i])
    return None


def build_segments(recs: list[Recording], dt: float, period: float, tau: float,
                   latch_offset: float, shape, extra: float = 0.01,
                   max_length: float = 0.25) -> Segments:  # fmt: skip
    """Cut every recording into segments (see the module docstring): per lock one segment from
    LEAD before it to SETTLE after the landing, then the stance up to LEAD before the next
    lock in pieces of at most ``max_length`` (a long stretch has more local minima). ``shape``:
    the foot of the run's configuration (for the gap seen in the poses)."""
    steps_per_period = round(period / dt)
    cols: dict[str, list] = {k: [] for k in (
        't0', 'steps', 'current0', 'sp', 'lock_t', 'pose_t', 'pose', 'enc_step', 'enc_theta',
        'state0', 'lock_index', 'recording', 'n_sp', 'n_lock', 'n_pose', 'n_enc', 'stance',
        'landing')}  # fmt: skip
    all_locks = []
    lock_base = 0
    sources = set()
    for r_index, rec in enumerate(recs):
        ground = Ground(rec, shape)
        locks = find_locks(rec, latch_offset)
        all_locks.append(locks)
        enc_time = rec.enc_t - latch_offset
        theta = rec.theta
        for i, lock in enumerate(locks):
            start = period * math.floor((lock - LEAD) / period + 1e-9)
            if i + 1 < len(locks):
                stop = period * math.floor((locks[i + 1] - LEAD) / period + 1e-9)
            else:
                stride = np.median(np.diff(locks)) if len(locks) > 1 else 0.25
                stop = min(start + stride, rec.enc_t[-1] - 0.01)
            if stop - start < 2 * LEAD or start < rec.enc_t[0] + 0.01:
                continue
            landing = _landing(rec, lock, stop, ground)
            first = stop if landing is None else landing + SETTLE
            first = min(stop, period * math.ceil(first / period - 1e-9))
            if stop - first < MIN_PIECE:
                first = stop
            bounds = [start, first]
            if landing is not None and landing - lock > 2 * MIN_FLIGHT_PIECE:
                # cut the hop in mid-flight: the landing's segment starts from a free flight,
                # so an error of the lock's segment does not carry into the landing
                mid = period * round(0.5 * (lock + landing) / period)
                bounds = [start, mid, first]
            if stop > first:
                pieces = max(1, math.ceil((stop - first) / max_length - 1e-9))
                more = first + (stop - first) * np.arange(1, pieces + 1) / pieces
                bounds += list(period * np.floor(more / period + 1e-9))
            for piece, (t0, t_end) in enumerate(itertools.pairwise(bounds)):
                lock_here = [lock - t0] if piece == 0 else []
                cols['landing'].append(landing is not None and t0 < landing < t_end)
                row = _segment(rec, t0, t_end, lock_here, enc_time, theta, dt, period, tau,
                               latch_offset, extra, steps_per_period, ground)  # fmt: skip
                if row is None:
                    cols['landing'].pop()
                    continue
                sources.add(row.pop('source'))
                for key, value in row.items():
                    cols[key].append(value)
                cols['lock_index'].append(lock_base + i)
                cols['recording'].append(r_index)
        lock_base += len(locks)
    if not cols['t0']:
        raise RecordingError('no hop could be cut into a segment (see the counts above)')
    return Segments(
        t0=np.asarray(cols['t0']),
        steps=np.asarray(cols['steps'], np.int64),
        current0=np.asarray(cols['current0'], float),
        sp_off=_offsets(cols['n_sp']),
        setpoint=np.concatenate(cols['sp']).astype(float),
        lock_off=_offsets(cols['n_lock']),
        lock_t=np.asarray([t for ts in cols['lock_t'] for t in ts], float),
        pose_off=_offsets(cols['n_pose']),
        pose_t=np.concatenate(cols['pose_t']),
        pose=np.concatenate(cols['pose'], axis=1),
        enc_off=_offsets(cols['n_enc']),
        enc_step=np.concatenate(cols['enc_step']).astype(np.int64),
        enc_theta=np.concatenate(cols['enc_theta']),
        state0=np.asarray(cols['state0'], float),
        locks=np.concatenate(all_locks) if all_locks else np.zeros(0),
        lock_index=np.asarray(cols['lock_index'], np.int64),
        recording=np.asarray(cols['recording'], np.int64),
        stance=np.asarray(cols['stance'], bool),
        landing=np.asarray(cols['landing'], bool),
        input_source=', '.join(sorted(sources)),
    )
