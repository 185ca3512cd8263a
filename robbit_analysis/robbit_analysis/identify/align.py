"""A Motive CSV export in place of the bag's poses, on the bag's clock. ROS-free.

Motive's export counts time from the start of its take; the bag counts the robot's clock. Their
offset comes from the hops: every lock throws the body into a backward spin, a jump of φ̇ of
some rad/s that the poses show within a frame, while the encoder gives each lock instant on the
bag's clock (hops.find_locks). The offset is the one that lines most locks up with a jump
(a vote over every pairing, 2 ms bins, then the median of the pairs in the winning bin); the
hop fit then refines what is left as the mocap latency. A CSV of another run, or of a time the
bag does not cover, lines up no more than chance: refused, with the counts.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from robbit_sim.mocap_frames import poses_to_planar
from robbit_sim.motive_csv import read_motive_csv

from .hops import find_locks
from .recording import Recording, RecordingError

JUMP = 5.0  # [rad/s] a rise of φ̇ over two frames that may be a lock
BIN = 0.002  # [s] offset vote bins
MATCH = 0.006  # [s] a jump within this of a lock (after the offset) is that lock's
MIN_MATCHED = 3


def read_csv_poses(path, rigid_body: str = '', up_axis: str = 'y_up', length_units: str = ''):
    """(t [s, the export's clock], planar (3, n)) of one rigid body of a Motive export."""
    try:
        take = read_motive_csv(path, length_units)
        track = take.world_track(rigid_body, 'y' if up_axis == 'y_up' else 'z')
    except (OSError, ValueError, KeyError) as error:
        raise RecordingError(f'{path}: {error}') from None
    ok = track.valid & np.all(np.isfinite(track.positions), axis=1)
    if ok.sum() < 50:
        raise RecordingError(f'{path}: only {int(ok.sum())} valid frames of {track.name!r}')
    p, q = track.positions[ok], track.quaternions[ok]
    x, y, phi = poses_to_planar(p[:, 0], p[:, 2], q[:, 0], q[:, 1], q[:, 2], q[:, 3])
    return track.times[ok], np.vstack((x, y, np.unwrap(phi)))


def spin_jumps(t: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """Times where φ̇ rises by more than JUMP within two frames (the lock's backward spin)."""
    if len(t) < 5:
        return np.zeros(0)
    rate = np.diff(phi) / np.diff(t)
    mid = 0.5 * (t[1:] + t[:-1])
    rise = rate[2:] - rate[:-2]
    at = mid[1:-1]
    peak = (rise > JUMP) & (rise >= np.roll(rise, 1)) & (rise >= np.roll(rise, -1))
    return at[peak]


def clock_offset(locks: np.ndarray, jumps: np.ndarray) -> tuple[float, int]:
    """(offset [s] with csv time + offset = bag time, locks matched)."""
    if not len(locks) or not len(jumps):
        return float('nan'), 0
    pairs = (locks[:, None] - jumps[None, :]).ravel()
    lo, hi = pairs.min(), pairs.max()
    bins = np.arange(lo - BIN, hi + 2 * BIN, BIN)
    counts, edges = np.histogram(pairs, bins)
    best = int(np.argmax(counts + np.concatenate((counts[1:], [0]))))  # two bins: the edge
    sel = pairs[(pairs >= edges[best] - BIN / 2) & (pairs < edges[best] + 2.5 * BIN)]
    offset = float(np.median(sel))
    matched = int(
        np.sum(np.min(np.abs(locks[:, None] - (jumps[None, :] + offset)), axis=1) < MATCH)
    )
    return offset, matched


def with_csv_poses(rec: Recording, path, latch_offset: float, **read) -> Recording:
    """``rec`` with the poses of a Motive export, shifted onto the bag's clock."""
    t_csv, planar = read_csv_poses(path, **read)
    locks = find_locks(rec, latch_offset)
    if len(locks) < MIN_MATCHED:
        raise RecordingError(
            f'{rec.source}: {len(locks)} brake lock(s) on the encoder: too few to put '
            f"{path} on the bag's clock"
        )
    jumps = spin_jumps(t_csv, planar[2])
    offset, matched = clock_offset(locks, jumps)
    need = max(MIN_MATCHED, int(0.5 * min(len(locks), len(jumps))))
    if matched < need:
        raise RecordingError(
            f'{path}: its clock does not overlap the bag {rec.source}: at the best offset '
            f"only {matched} of the bag's {len(locks)} locks (bag {rec.enc_t[0]:.2f}-"
            f"{rec.enc_t[-1]:.2f} s) meet one of the export's {len(jumps)} spin-ups "
            f'(export {t_csv[0]:.2f}-{t_csv[-1]:.2f} s); need {need}. Is it the export of this '
            'run?'
        )
    t = t_csv + offset
    inside = (t >= rec.enc_t[0]) & (t <= rec.enc_t[-1])
    return replace(
        rec,
        source=f'{rec.source} + {path}',
        pose_t=t[inside],
        pose=planar[:, inside],
        pose_source=f'{path} (Motive CSV, offset {offset:+.4f} s, {matched} locks lined up)',
        mocap_offset=offset,
    )
