"""The brake's delay: servo travel time from the delays between brake commands and locks.

ROS-free. A brake command (``hw/servo/command`` to the engage width, stamped with the sample
it answers) reaches the servo ``apply`` s later (the link; sim: the next control period, or
``lockstep_command_delay`` of them), waits for the servo's next frame (its 20 ms pulse
period: a new width is taken at frame boundaries ``frame_phase + n·P``), then the horn travels
for ``travel`` s and the plate locks the flywheel (the encoder shows the instant; the hop fit
refines it). So

    lock_i = F(t_i + apply) + travel,   F(t) = the first frame boundary at or after t

and the waits F(t_i + apply) − t_i − apply lie in [0, P). Two things pin the travel time:

- the waits: travel ∈ [max_i (lock_i − t_i − apply) − P, min_i (lock_i − t_i − apply)],
  an interval of width ≈ 2P/n for n brakes with waits spread over the frame (the *edge*
  estimate; needs the link delay ``apply``, not the frame phase);
- the frame grid, when its phase is known (the sim's frames start with its clock): every
  (lock_i − phase) mod P is the same, travel mod P, to the physics step (the sim locks at
  the start of the step the horn arrives in: lock_i ∈ [F + travel − dt, F + travel)); the
  edge estimate picks the branch (travel = that + n·P).

The servo's speed in sim_node's units is (engage − release pulse) · degrees_per_us / travel.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math

import numpy as np

TRAVEL = 'servo.speed_deg_per_s'
MAX_DELAY = 0.25  # [s] a lock later than this after the command is not that command's


@dataclass
class BrakeDelay:
    """The travel time estimate and what it rests on."""

    travel: float  # [s]
    ci95: tuple[float, float]
    method: str  # 'frame grid' or 'edges'
    apply: float  # link delay assumed [s]
    frame_period: float
    frame_phase: float | None
    brakes: int
    edge_interval: tuple[float, float]
    delays: np.ndarray = field(default_factory=lambda: np.zeros(0))  # lock − command [s]
    waits: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def travel_angle(self, sim: dict) -> float:
        """Horn travel [deg] between the release and engage widths."""
        return (
            abs(sim['servo.engage_pulse_us'] - sim['servo.release_pulse_us'])
            * sim['servo.degrees_per_us']
        )

    def speed(self, sim: dict) -> tuple[float, tuple[float, float]]:
        angle = self.travel_angle(sim)
        lo, hi = self.ci95
        return angle / self.travel, (angle / hi, angle / max(lo, 1e-6))

    def estimates(self, sim: dict) -> dict:
        from .fit import Estimate

        speed, (lo, hi) = self.speed(sim)
        start = float(sim[TRAVEL])
        return {
            TRAVEL: Estimate(
                TRAVEL,
                speed,
                (lo, hi),
                True,
                False,
                start,
                'deg/s',
                'servo horn speed (travel time = horn travel / speed)',
                f'travel {self.travel * 1e3:.2f} ms from {self.brakes} brake delays '
                f'({self.method})',
            )
        }


def link_delay(recorded: dict, period: float) -> float:
    """How long after its stamp a servo command reaches the servo [s], from the run's
    recorded timing: the sim applies it at the next period boundary (realtime, max) or
    ``lockstep_command_delay`` boundaries later (lockstep)."""
    if recorded.get('pacing') == 'lockstep':
        return max(1, int(recorded.get('lockstep_command_delay', 4))) * period
    return period


def _pairs(commands: np.ndarray, locks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each lock with the latest brake command before it (None when none is near)."""
    idx = np.searchsorted(commands, locks) - 1
    ok = idx >= 0
    t_cmd = np.where(ok, commands[np.clip(idx, 0, None)], np.nan)
    ok &= (locks - t_cmd) < MAX_DELAY
    return t_cmd[ok], locks[ok]


def fit_brake_delay(recs, segs, local, sim: dict, frame_phase: float | None = 0.0) -> BrakeDelay:
    """The travel time from every recording's brake commands and the fitted lock instants.

    ``frame_phase``: where the servo's frames start on the bag's clock [s] (0: the sim's,
    whose servo starts with its clock; None: unknown, the edge estimate alone)."""
    from .model import LOCK_SHIFT

    period = float(sim['control_period'])
    dt = float(sim['physics.dt'])
    P = float(sim['servo.frame_period'])
    apply = link_delay(recs[0].recorded_sim, period)
    has_lock = np.diff(segs.lock_off) > 0
    lock_at = np.full(len(segs.locks), np.nan)
    idx = np.flatnonzero(has_lock)
    lock_at[segs.lock_index[idx]] = (
        segs.t0[idx] + segs.lock_t[segs.lock_off[idx]] + local[idx, LOCK_SHIFT]
    )
    base = 0
    t_cmd, t_lock = [], []
    for rec in recs:
        n = len(segs.locks[base:]) if rec is recs[-1] else None
        sel = np.flatnonzero(segs.recording[idx] == recs.index(rec))
        locks = lock_at[segs.lock_index[idx[sel]]]
        c, lk = _pairs(np.sort(rec.engage_times()), np.sort(locks[np.isfinite(locks)]))
        t_cmd.append(c)
        t_lock.append(lk)
        _ = n
    t_cmd = np.concatenate(t_cmd) if t_cmd else np.zeros(0)
    t_lock = np.concatenate(t_lock) if t_lock else np.zeros(0)
    if len(t_cmd) < 3:
        from .recording import RecordingError

        raise RecordingError(
            f'only {len(t_cmd)} brake command(s) paired with a lock: the servo travel time '
            'needs hw/servo/command in the bag (or leave servo.speed_deg_per_s out of --fit)'
        )
    d = t_lock - t_cmd - apply  # travel + wait
    lo_edge, hi_edge = float(d.max() - P), float(d.min())
    if P <= 0:
        travel = float(np.mean(d)) + 0.5 * dt
        sd = math.sqrt(np.var(d, ddof=1) / len(d) + dt * dt / 12.0)
        ci = (travel - 1.96 * sd, travel + 1.96 * sd)
        return BrakeDelay(travel, ci, 'no frames', apply, P, frame_phase, len(d),
                          (lo_edge, hi_edge), d + apply, d * 0)  # fmt: skip
    if frame_phase is not None:
        # every lock sits travel (mod P) after the frame grid, within one physics step
        rel = np.mod(t_lock - frame_phase, P)
        centre = (
            P
            / (2 * math.pi)
            * math.atan2(
                np.mean(np.sin(2 * math.pi * rel / P)), np.mean(np.cos(2 * math.pi * rel / P))
            )
        )
        rel = np.mod(rel - centre + P / 2, P) - P / 2 + centre
        c = float(np.mean(rel)) + 0.5 * dt
        candidates = c + P * np.arange(-1, 12)
        mid = 0.5 * (lo_edge + hi_edge)
        travel = float(candidates[np.argmin(np.abs(candidates - mid))])
        if lo_edge - 0.003 <= travel <= hi_edge + 0.003:
            sd = math.sqrt(np.var(rel, ddof=1) / len(rel) + dt * dt / 12.0)
            waits = d - travel
            return BrakeDelay(travel, (travel - 1.96 * sd, travel + 1.96 * sd), 'frame grid',
                              apply, P, frame_phase, len(d), (lo_edge, hi_edge), d + apply,
                              waits)  # fmt: skip
    # the edges alone: the travel lies in [lo, hi]; flat belief over it
    if hi_edge < lo_edge:  # the delays spread over more than a frame: jitter; widen
        lo_edge, hi_edge = hi_edge, lo_edge
    travel = 0.5 * (lo_edge + hi_edge)
    half = 0.5 * (hi_edge - lo_edge)
    return BrakeDelay(travel, (travel - 0.95 * half - 0.5 * dt, travel + 0.95 * half + 0.5 * dt),
                      'edges', apply, P, None, len(d), (lo_edge, hi_edge), d + apply,
                      d - travel)  # fmt: skip
