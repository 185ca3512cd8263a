"""brake_trigger's decisions around the MSI cycle, ROS-free: stale encoder, enable, brake latch.

:class:`BrakeLogic` holds what the node used to keep in its own fields: whether the cycle runs
(``~/enable``, parameter ``enabled``), whether the encoder stream is stale (no sample for
``encoder_timeout`` of node-clock time), and the brake level last sent.  The node
(``brake_trigger``) gives it the sample times and speeds, and publishes what it decides: the
brake goes out only when the level changes, the torque through the node's send-on-change
heartbeat.  Tested without ROS (test_brake_logic.py).
"""

from __future__ import annotations

from typing import NamedTuple

from robbit_control.msi import MsiCycle


class SampleStep(NamedTuple):
    """What one encoder sample asks of the node."""

    restarted: bool  # the stream was stale and is back: the cycle restarted (charging)
    brake: bool | None  # the new brake level to send, None when it does not change
    torque: float  # the setpoint of this sample [N·m, flywheel side]
    out: object  # MsiCycle.update's output, None while the cycle is disabled


class StaleStep(NamedTuple):
    """What a stale encoder stream asks of the node (torque 0 is always sent)."""

    newly_stale: bool  # first check that found the stream stale: log it once
    elapsed: float  # time since the last sample [s]
    brake: bool | None  # the safe brake level to send, None when it is already there


class BrakeLogic:
    """Enable, staleness and the brake latch of one MSI cycle (n = 1)."""

    def __init__(self, cycle: MsiCycle, enabled: bool = True) -> None:
        self.cycle = cycle
        self.enabled = bool(enabled)
        self.brake = False  # last brake level sent
        self.last_sample: float | None = None  # node-clock time of the last sample [s]
        self.stale = False
        self.stale_clock: float | None = None  # node-clock time of a wall-time stale stop [s]

    def _change(self, level: bool) -> bool | None:
        if level == self.brake:
            return None
        self.brake = level
        return level

    def on_sample(self, now: float, t: float, velocity: float) -> SampleStep:
        """A sample stamped ``t`` [s] with the relative speed [rad/s], arriving at ``now``."""
        if self.stale and now == self.stale_clock:
            # stale by the wall-time check and the clock has not moved since: still stale
            return SampleStep(False, None, 0.0, None)
        self.last_sample = now
        restarted = self.stale
        if self.stale:
            self.stale = False
            self.cycle.reset(keep_hops=True)
        if not self.enabled:
            return SampleStep(restarted, self._change(False), 0.0, None)
        out = self.cycle.update(t, velocity)
        return SampleStep(restarted, self._change(bool(out.brake[0])), float(out.torque[0]), out)

    def check(self, now: float, timeout: float, safe_brake: bool) -> StaleStep | None:
        """None while samples come (or none came yet); else the stale stream's step."""
        if self.last_sample is None or now - self.last_sample <= timeout:
            return None
        newly_stale = not self.stale
        self.stale = True
        return StaleStep(newly_stale, now - self.last_sample, self._change(safe_brake))

    def go_stale(self, now: float, safe_brake: bool) -> StaleStep:
        """The wall-time check found no new sample (the clock stopped): stale at ``now``
        until a sample comes on a clock that has moved."""
        newly_stale = not self.stale
        self.stale = True
        self.stale_clock = now
        elapsed = 0.0 if self.last_sample is None else now - self.last_sample
        return StaleStep(newly_stale, elapsed, self._change(safe_brake))

    def set_enabled(self, enabled: bool) -> tuple[bool, bool | None]:
        """(changed, brake level to send); enabling restarts with a fresh stance, disabling
        releases the brake (the node then sends torque 0)."""
        if enabled == self.enabled:
            return False, None
        self.enabled = enabled
        if enabled:
            self.cycle.reset(keep_hops=True)
            return True, None
        return True, self._change(False)

    def release(self) -> bool | None:
        """The brake release to send on shutdown, None when it is already released."""
        return self._change(False)
