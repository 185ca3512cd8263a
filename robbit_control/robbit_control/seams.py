"""The driver seams, ROS-free: what motor_driver needs from a motor link, brake_trigger from
a brake.

``transports`` (topic / EPOS2) implements :class:`MotorTransport`, ``links`` (topic / serial)
:class:`ServoLink`.  Kept apart from both so that the serial implementations
(``epos2_transport``, ``serial_servo_link``) and the factories import this module, not each
other: the dependencies point one way.
"""

from __future__ import annotations

from collections import deque
import time
from typing import NamedTuple, Protocol


class MotorFeedback(NamedTuple):
    """One sample from the motor controller, device units, motor side."""

    position_counts: int  # [counts]
    velocity_rpm: int  # [rpm]
    current_ma: int  # [mA]
    statusword: int  # CiA 402
    stamp: object = None  # builtin_interfaces/Time of the sample when the transport knows it


class MotorTransport(Protocol):
    """What motor_driver needs from a motor controller link."""

    def send(self, current_ma: int, stamp=None) -> None:
        """Command a motor current [mA]; ``stamp`` (builtin_interfaces/Time) tags the command."""

    @property
    def cycle_rate(self) -> float:
        """Achieved feedback (cycle) rate [Hz], 0 when not measured yet."""

    @property
    def fault(self) -> str:
        """'' when the link is healthy, else a short description."""

    def close(self) -> None:
        """Command zero current (best effort, confirmed when possible) and release the link."""


class ServoLink(Protocol):
    """What brake_trigger needs from the brake actuator."""

    def set_pulse_widths(self, engage_us: int, release_us: int) -> None:
        """Pulse widths [µs] of the engaged and the released plate."""

    def command(self, engage: bool, stamp=None) -> None:
        """Engage (True) or release the brake; ``stamp`` (builtin_interfaces/Time) tags it."""

    def close(self) -> None:
        """Release the link (leaves the servo where it is)."""


class RateMeter:
    """Rate of events over the last ``window`` arrivals [Hz], 0 until two have come: every
    transport's ``cycle_rate``."""

    def __init__(self, window: int = 200) -> None:
        self._times: deque[float] = deque(maxlen=max(2, window))

    def tick(self, now: float | None = None) -> None:
        """One event at ``now`` [s] (default: ``time.monotonic()``)."""
        self._times.append(time.monotonic() if now is None else now)

    def clear(self) -> None:
        self._times.clear()

    @property
    def rate(self) -> float:
        times = self._times
        if len(times) < 2 or times[-1] <= times[0]:
            return 0.0
        return (len(times) - 1) / (times[-1] - times[0])
