"""SimulatedMocap (robbit_sim.mocap, ROS-free): sampling, noise, latency, dropouts."""

import itertools
import math

import numpy as np
import pytest

from robbit_sim.mocap import SimulatedMocap
from robbit_sim.mocap_frames import pose_to_planar

MS = 1_000_000


def feed(model, seconds, trajectory):
    frames = []
    for k in range(round(seconds * 1000) + 1):
        t = k * MS
        frames += model.add_state(t, *trajectory(t * 1e-9))
    return frames


def lossless(**settings):
    """A SimulatedMocap that drops no frame (no dropout bursts, no single losses)."""
    return SimulatedMocap(dropout_probability=0.0, single_frame_loss=0.0, **settings)


def line(t):
    return (0.5 * t, 0.1 + 0.01 * t, -3.0 * t)


def test_noise_free_frames_sample_the_truth_at_exposure_time():
    model = lossless(
        rate=250.0,
        latency=0.006,
        frame_jitter=0.0001,
        position_noise_std=0.0,
        angle_noise_std=0.0,
    )
    frames = feed(model, 1.0, line)
    assert len(frames) == 250 - 1  # exposures in [0, 1 s] minus the ones still in flight
    for f in frames:
        t = f.stamp_ns * 1e-9
        assert abs(f.stamp_ns - round(t * 250) * 4 * MS) <= 100_000  # on the grid +- jitter
        x, y, phi = pose_to_planar(f.position, f.orientation)
        ex, ey, ephi = line(t)
        assert (x, y, f.position[1]) == pytest.approx((ex, ey, 0.0), abs=1e-12)
        assert phi == pytest.approx(math.remainder(ephi, 2 * math.pi), abs=1e-9)


def test_publication_stamps_lag_the_pose_by_the_latency():
    """stamp='publication' (a driver stamping on receipt): the same pose, stamped latency later."""
    settings = dict(latency=0.006, frame_jitter=0.0, position_noise_std=0.0, angle_noise_std=0.0)
    exposure = feed(lossless(**settings), 0.5, line)
    published = feed(lossless(stamp='publication', **settings), 0.5, line)
    assert len(published) == len(exposure) > 100
    for e, p in zip(exposure, published, strict=True):
        assert p.stamp_ns - e.stamp_ns == 6 * MS
        assert p.position == e.position and p.orientation == e.orientation
    with pytest.raises(ValueError, match='stamp must be one of'):
        lossless(stamp='receipt')


def test_frames_are_released_after_the_latency():
    model = lossless(latency=0.006, frame_jitter=0.0)
    released = {}
    for k in range(100):
        for f in model.add_state(k * MS, 0.0, 0.1, 0.0):
            released[f.stamp_ns] = k * MS
    assert released
    assert all(out - stamp == 6 * MS for stamp, out in released.items())


def test_noise_has_the_configured_spread():
    model = lossless(position_noise_std=0.0005, angle_noise_std=0.003, seed=3)
    frames = feed(model, 8.0, lambda t: (0.2, 0.1, 0.4))
    positions = np.array([f.position for f in frames])
    phis = np.array([pose_to_planar(f.position, f.orientation)[2] for f in frames])
    np.testing.assert_allclose(positions.std(axis=0), 0.0005, rtol=0.1)
    np.testing.assert_allclose(positions.mean(axis=0), [0.2, 0.0, 0.1], atol=1e-4)
    assert phis.std() == pytest.approx(0.003, rel=0.1)


def test_dropouts_come_in_bursts_with_the_configured_mean_length():
    model = SimulatedMocap(
        dropout_probability=0.01, dropout_mean_length=10.0, single_frame_loss=0.0, seed=1
    )
    frames = feed(model, 200.0, lambda t: (0.0, 0.1, 0.0))
    seen = sorted(round(f.stamp_ns / (4 * MS)) for f in frames)
    gaps = [b - a - 1 for a, b in itertools.pairwise(seen) if b - a > 1]
    assert len(gaps) > 100
    assert np.mean(gaps) == pytest.approx(10.0, rel=0.25)
    # stationary fraction lost: p/(p + 1/L) = 0.01 / 0.11
    assert model.dropped / model.frames == pytest.approx(0.01 / 0.11, rel=0.25)


def test_same_seed_same_frames():
    a = feed(SimulatedMocap(seed=5), 2.0, line)
    b = feed(SimulatedMocap(seed=5), 2.0, line)
    assert [(f.stamp_ns, f.position, f.orientation) for f in a] == [
        (f.stamp_ns, f.position, f.orientation) for f in b
    ]
