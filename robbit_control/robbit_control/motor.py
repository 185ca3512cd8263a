"""Motor-driver logic, ROS-free: torque <-> current, limits, setpoint checks, watchdog, encoder.

The EC 60 flat drives the flywheel through a 2.4:1 reduction (the motor turns 2.4x the
flywheel; docs/hardware.md). The stack's torques are flywheel side (docs/design.md
§2, ``torque_reference: flywheel``); the EPOS2 speaks motor-side device units:

    i_motor [A] = T_flywheel / (gear_ratio · k_T)          (ideal gear, no losses)
    ω_flywheel [rad/s] = rpm_motor · 2π/60 / gear_ratio
    θ_flywheel [rad] = counts · 2π/counts_per_revolution / gear_ratio

Encoder readings are relative to the body: the motor's stator is fixed in the body.
``direction`` (+1/-1) maps a motor wired the other way round.

:class:`MotorController` is the whole driver decision (what current to command for a setpoint,
when the watchdog trips, what state to report), driven by sim time so a node only translates
messages; the ROS node is ``motor_driver.py``.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

from robbit_common.robot import COUNTS_PER_REVOLUTION, GEAR_RATIO, TORQUE_CONSTANT

TORQUE_REFERENCES = ('flywheel', 'motor')


def flywheel_torque(value: float, reference: str, gear_ratio: float = GEAR_RATIO) -> float:
    """A torque given at ``reference`` ('flywheel' or 'motor') as flywheel-side torque [N·m]."""
    if reference == 'flywheel':
        return value
    if reference == 'motor':
        return value * gear_ratio
    raise ValueError(f"torque_reference must be one of {TORQUE_REFERENCES}, got '{reference}'")


@dataclass(frozen=True)
class MotorModel:
    """Gear and motor constants of the flywheel drive.

    :param gear_ratio: motor turns per flywheel turn (> 0)
    :param torque_constant: k_T [N·m/A], motor side (> 0)
    :param counts_per_revolution: encoder counts per motor revolution (> 0)
    :param direction: +1 when positive motor current spins the flywheel up in +φ, else -1
    """

    gear_ratio: float = GEAR_RATIO
    torque_constant: float = TORQUE_CONSTANT
    counts_per_revolution: int = COUNTS_PER_REVOLUTION
    direction: int = 1

    def __post_init__(self) -> None:
        for name in ('gear_ratio', 'torque_constant', 'counts_per_revolution'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f'{name} must be positive, got {value}')
        if self.direction not in (1, -1):
            raise ValueError(f'direction must be +1 or -1, got {self.direction}')

    def current_for_torque(self, torque: float) -> float:
        """Motor current [A] for a flywheel-side torque [N·m]."""
        return self.direction * torque / (self.gear_ratio * self.torque_constant)

    def torque_for_current(self, current: float) -> float:
        """Flywheel-side torque [N·m] of a motor current [A]."""
        return self.direction * current * self.gear_ratio * self.torque_constant

    def flywheel_position(self, position_counts: int) -> float:
        """Flywheel angle relative to the body [rad] from motor encoder counts."""
        return (
            self.direction
            * position_counts
            * (2.0 * math.pi / self.counts_per_revolution)
            / self.gear_ratio
        )

    def flywheel_velocity(self, velocity_rpm: float) -> float:
        """Flywheel speed relative to the body [rad/s] from motor speed [rpm]."""
        return self.direction * velocity_rpm * (2.0 * math.pi / 60.0) / self.gear_ratio


@dataclass(frozen=True)
class MotorLimits:
    """Torque and current limits; both apply, the tighter one wins.

    :param torque_limit: |T| bound [N·m, flywheel side]
    :param current_limit: |i| bound [A, motor side] (EPOS2 24/5: 5 A continuous)
    """

    torque_limit: float = 0.5
    current_limit: float = 5.0

    def __post_init__(self) -> None:
        for name in ('torque_limit', 'current_limit'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f'{name} must be >= 0 and finite, got {value}')


@dataclass(frozen=True)
class CurrentCommand:
    """What to send for one setpoint: device units plus what it means.

    current_ma: motor current [mA, int]; torque_applied: flywheel torque that current gives
    [N·m]; limited: '' or which limit clipped the setpoint; error: '' or why it was rejected.
    """

    current_ma: int
    torque_applied: float
    limited: str = ''
    error: str = ''


def command_for_torque(torque: float, model: MotorModel, limits: MotorLimits) -> CurrentCommand:
    """Convert a flywheel torque setpoint [N·m] into a limited motor current command.

    NaN and ±inf are rejected: zero current with the reason in ``error``.
    """
    if not isinstance(torque, (int, float)) or not math.isfinite(torque):
        return CurrentCommand(0, 0.0, error=f'rejected non-finite torque setpoint {torque!r}')
    limited = ''
    applied = torque
    if abs(applied) > limits.torque_limit:
        applied = math.copysign(limits.torque_limit, applied)
        limited = f'torque limit {limits.torque_limit:g} N*m'
    current = model.current_for_torque(applied)
    if abs(current) > limits.current_limit:
        current = math.copysign(limits.current_limit, current)
        limited = f'current limit {limits.current_limit:g} A'
    current_ma = round(current * 1000.0)
    return CurrentCommand(current_ma, model.torque_for_current(current_ma / 1000.0), limited)


class Watchdog:
    """Trips when no valid setpoint came for longer than ``timeout`` [s] of (sim) time.

    Not armed until the first :meth:`feed`. A clock that jumps back (sim reset) restarts the
    interval instead of waiting for time to catch up.
    """

    def __init__(self, timeout: float) -> None:
        if not (math.isfinite(timeout) and timeout > 0.0):
            raise ValueError(f'watchdog timeout must be > 0 s, got {timeout}')
        self.timeout = timeout
        self.last_feed: float | None = None
        self.tripped = False

    def feed(self, t: float) -> bool:
        """A valid setpoint at ``t`` [s]; True if this recovers a tripped watchdog."""
        recovered = self.tripped
        self.last_feed = t
        self.tripped = False
        return recovered

    def check(self, t: float) -> bool:
        """True exactly once, at the first check past the timeout."""
        if self.last_feed is None or self.tripped:
            return False
        if t < self.last_feed:
            self.last_feed = t
            return False
        if t - self.last_feed > self.timeout + 1e-9:  # 1 ns: float noise of sim-time stamps
            self.tripped = True
            return True
        return False


class StallWatch:
    """Trips when a watched value (a sim time) stays the same for ``timeout`` s of wall time.

    The sim-time watchdogs cannot fire when the clock itself stops (sim_node killed or hung):
    their timers never run. This check runs on a wall-clock timer and looks only at what the
    data path already stored (the sim time of the last setpoint or sample), so it adds no work
    per sample. Not armed until the value has moved once (a clock held at t = 0 before the sim
    starts is not a stall); ``timeout`` 0 turns it off (lockstep, where the clock may stop).
    """

    def __init__(self, timeout: float) -> None:
        if not (math.isfinite(timeout) and timeout >= 0.0):
            raise ValueError(f'wall timeout must be >= 0 s, got {timeout}')
        self.timeout = timeout
        self._value = None
        self._since: float | None = None  # wall time the value last changed [s]
        self.tripped = False

    def check(self, value, wall: float) -> bool:
        """``value`` now, at wall time ``wall`` [s]; True exactly once per stall."""
        if value != self._value:
            armed = self._value is not None or bool(value)
            self._value, self._since = value, wall if armed else None
            self.tripped = False
            return False
        if self.timeout <= 0.0 or self._since is None or self.tripped:
            return False
        if wall - self._since > self.timeout:
            self.tripped = True
            return True
        return False

    def hold(self, wall: float) -> None:
        """The clock stands still on purpose (the sim is paused): a stall counts from ``wall``
        [s] on, so the time paused never trips it."""
        if self._since is not None:
            self._since = wall

    @property
    def value(self):
        """The value last seen."""
        return self._value


class MotorController:
    """The driver's decisions for one motor, in sim time; no I/O.

    :meth:`on_setpoint` and :meth:`on_tick` return the :class:`CurrentCommand` to send (or None
    when nothing changes); the attributes are what motor/state reports.
    """

    def __init__(
        self,
        model: MotorModel | None = None,
        limits: MotorLimits | None = None,
        watchdog_timeout: float = 0.05,
    ) -> None:
        self.model = model or MotorModel()
        self.limits = limits or MotorLimits()
        self.watchdog = Watchdog(watchdog_timeout)
        self.torque_setpoint = 0.0  # last valid setpoint [N·m]
        self.command = CurrentCommand(0, 0.0)
        self.enabled = False
        self.fault = ''

    @property
    def watchdog_tripped(self) -> bool:
        return self.watchdog.tripped

    def on_setpoint(self, t: float, torque: float) -> CurrentCommand:
        """A setpoint [N·m, flywheel side] arrived at sim time ``t`` [s]."""
        command = command_for_torque(torque, self.model, self.limits)
        if command.error:
            self.enabled = False
            self.fault = command.error
        else:
            self.watchdog.feed(t)
            self.torque_setpoint = float(torque)
            self.enabled = True
            self.fault = command.limited
        self.command = command
        return command

    def on_tick(self, t: float) -> CurrentCommand | None:
        """Periodic check at sim time ``t`` [s]; a zero-current command when the watchdog trips."""
        if self.watchdog.check(t):
            self.enabled = False
            self.fault = f'watchdog: no torque setpoint for more than {self.watchdog.timeout:g} s'
            self.command = CurrentCommand(0, 0.0, error=self.fault)
            return self.command
        return None

    def trip(self, reason: str) -> CurrentCommand:
        """Zero current for ``reason`` (the wall-time watchdog); a valid setpoint recovers."""
        self.watchdog.tripped = True
        self.enabled = False
        self.fault = reason
        self.command = CurrentCommand(0, 0.0, error=reason)
        return self.command

    def stop(self) -> CurrentCommand:
        """Zero current (shutdown)."""
        self.enabled = False
        self.command = CurrentCommand(0, 0.0)
        return self.command
