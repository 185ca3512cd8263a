"""Send-on-change with a heartbeat: the rule both drivers use for their command streams. ROS-free.

A torque setpoint or a motor current changes about twice per hop while the encoder that drives
the decision runs at 1 kHz. Sending every decision costs every subscriber one message delivery
per sample (≈ 45 µs of CPU each in rclpy) for nothing; sending only changes would leave a
watchdog downstream unable to tell a steady command from a dead sender. So a value goes out
when it differs from the last one sent, or when ``heartbeat`` seconds (sim time) have passed
since the last send; the watchdog downstream then needs a timeout longer than the heartbeat.

``heartbeat = 0`` sends every value: the per-sample handshake of lockstep pacing needs that
(the sim waits for a command answering each sample).
"""

from __future__ import annotations

import math


class ChangeOrHeartbeat:
    """Whether a value is due to be sent at time ``t`` [s]."""

    def __init__(self, heartbeat: float) -> None:
        self.heartbeat = heartbeat
        self.reset()

    @property
    def heartbeat(self) -> float:
        """Longest time between two sends [s]; 0 sends every value."""
        return self._heartbeat

    @heartbeat.setter
    def heartbeat(self, value: float) -> None:
        if not (math.isfinite(value) and value >= 0.0):
            raise ValueError(f'heartbeat must be a finite time >= 0 s, got {value}')
        self._heartbeat = float(value)

    def reset(self) -> None:
        """Forget the last send: the next value goes out whatever it is."""
        self._value = None
        self._time = -math.inf
        self.sent = 0
        self.held = 0

    def offer(self, value, t: float) -> bool:
        """True (and remembered as sent) when ``value`` is due at ``t``; False to hold it."""
        if (
            self._heartbeat == 0.0
            or value != self._value
            or t - self._time >= self._heartbeat - 1e-9
            or t < self._time  # time went back (a new run): start over
        ):
            self._value = value
            self._time = t
            self.sent += 1
            return True
        self.held += 1
        return False
