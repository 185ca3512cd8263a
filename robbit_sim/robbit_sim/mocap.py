"""The motion-capture model of mocap_node's sim backend, ROS-free (docs/sim.md, "mocap_node").

:class:`SimulatedMocap` takes the sim's ground truth (sim/state) and gives camera frames
(:class:`MocapFrame`): sampling at exposure instants, noise, occlusion dropouts, latency.
The node (``mocap_node``) only wires it to the topics; its tests need no ROS
(test_mocap_model.py).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from .mocap_frames import planar_to_pose, quaternion_multiply, small_rotation_quaternion

NS_PER_S = 1_000_000_000
STAMPS = ('exposure', 'publication')


@dataclass
class MocapFrame:
    """One pose: exposure time [ns], position [m] (x, y, z), quaternion (x, y, z, w)."""

    stamp_ns: int
    position: tuple
    orientation: tuple


class SimulatedMocap:
    """Ground truth in, camera frames out: sampling, noise, dropouts, latency. ROS-free.

    Feed `add_state(stamp_ns, x, y, phi)` with the sim states in time order; it returns the
    frames whose publication time (exposure + latency) has been reached by that stamp.
    """

    def __init__(
        self,
        rate: float = 250.0,
        latency: float = 0.006,
        frame_jitter: float = 0.0001,
        position_noise_std: float = 0.0002,
        angle_noise_std: float = 0.00175,
        dropout_probability: float = 0.002,
        dropout_mean_length: float = 20.0,
        single_frame_loss: float = 0.001,
        seed: int = 0,
        stamp: str = 'exposure',
    ) -> None:
        if not rate > 0.0 or latency < 0.0 or frame_jitter < 0.0 or dropout_mean_length < 1.0:
            raise ValueError('need rate > 0, latency >= 0, frame_jitter >= 0, mean length >= 1')
        if stamp not in STAMPS:
            raise ValueError(f'stamp must be one of {STAMPS}, got {stamp!r}')
        # 'publication': stamped when published, as a driver that stamps on receipt does; the
        # pose then lags its stamp by the latency (what robbit-identify's mocap latency fits)
        self.stamp_offset_ns = 0 if stamp == 'exposure' else round(latency * NS_PER_S)
        self.frame_ns = round(NS_PER_S / rate)
        if frame_jitter * NS_PER_S * 2 >= self.frame_ns:
            raise ValueError('frame_jitter must be below half a frame period')
        self.latency_ns = round(latency * NS_PER_S)
        self.jitter_ns = frame_jitter * NS_PER_S
        self.position_noise_std = position_noise_std
        self.angle_noise_std = angle_noise_std
        self.p_burst = dropout_probability
        self.p_recover = 1.0 / dropout_mean_length
        self.single_frame_loss = single_frame_loss
        self.rng = np.random.default_rng(seed)
        self.frames = 0  # exposures so far
        self.dropped = 0
        self._occluded = False
        self._previous = None
        self._state_interval = NS_PER_S  # smallest sim/state interval seen (its nominal period)
        self._next_index = None
        self._next_exposure = None
        self._pending: deque[tuple[int, MocapFrame]] = deque()

    def _draw_exposure(self, index: int) -> int:
        jitter = self.rng.uniform(-self.jitter_ns, self.jitter_ns) if self.jitter_ns else 0.0
        return index * self.frame_ns + round(jitter)

    def add_state(self, stamp_ns: int, x: float, y: float, phi: float) -> list[MocapFrame]:
        current = (stamp_ns, x, y, phi)
        previous = self._previous
        if previous is not None and stamp_ns < previous[0]:
            previous = None  # the clock went back (a new sim): start over
            self._pending.clear()
        if previous is None or self._next_index is None:
            self._next_index = -(-stamp_ns // self.frame_ns)  # first exposure at or after now
            self._next_exposure = self._draw_exposure(self._next_index)
        self._previous = current
        if previous is not None and stamp_ns > previous[0]:
            self._state_interval = min(self._state_interval, stamp_ns - previous[0])
        while self._next_exposure <= stamp_ns:
            exposure = self._next_exposure
            if previous is None or exposure <= previous[0]:
                sample = current if previous is None else previous
                planar = sample[1:]
            else:
                w = (exposure - previous[0]) / (stamp_ns - previous[0])
                planar = tuple(a + w * (b - a) for a, b in zip(previous[1:], current[1:]))
            # Truth missing around this exposure (sim/state samples lost on a loaded host, a
            # gap of over 3 nominal intervals): no pose rather than one interpolated across
            # the gap, as a camera losing the body.
            seen = previous is None or stamp_ns - previous[0] <= 3 * self._state_interval
            self._expose(exposure, *planar, seen=seen)
            self._next_index += 1
            self._next_exposure = self._draw_exposure(self._next_index)
        out = []
        while self._pending and self._pending[0][0] <= stamp_ns:
            out.append(self._pending.popleft()[1])
        return out

    def _expose(self, exposure_ns: int, x: float, y: float, phi: float, seen=True) -> None:
        self.frames += 1
        rng = self.rng
        # draw every random number for every frame so dropouts do not shift the noise stream
        noise_p = rng.normal(0.0, 1.0, 3) * self.position_noise_std
        noise_a = rng.normal(0.0, 1.0, 3) * self.angle_noise_std
        u_burst, u_single = rng.random(2)
        if self._occluded:
            self._occluded = u_burst >= self.p_recover
        else:
            self._occluded = u_burst < self.p_burst
        if self._occluded or u_single < self.single_frame_loss or not seen:
            self.dropped += 1
            return
        position, q = planar_to_pose(x, y, phi)
        position = tuple(float(p + n) for p, n in zip(position, noise_p))
        if self.angle_noise_std > 0.0:
            q = tuple(float(v) for v in quaternion_multiply(small_rotation_quaternion(noise_a), q))
        self._pending.append(
            (
                exposure_ns + self.latency_ns,
                MocapFrame(exposure_ns + self.stamp_offset_ns, position, q),
            )
        )
