"""Device models the sim node puts between the wire (`hw/*` topics) and the physics. ROS-free.

- `Epos2Model`: maxon EPOS2 in current mode (CiA 402 "operation enabled") driving the EC 60 flat
  through the 2.4:1 gear, with the motor encoder as the EPOS2 reports it (docs/hardware.md).
  Device units on the motor side: mA, quadrature counts, rpm. The physics sees SI on the
  flywheel side: torque [N·m], θ [rad], θ̇ [rad/s].
- `ServoModel`: the Parallax standard servo that moves the brake plate (docs/hardware.md):
  pulse width [µs] → angle [deg], a 20 ms frame, a rate-limited plate.

Numbers tagged [U] (unverified) in docs/hardware.md (motor constants, servo speed, encoder
resolution) are parameters with the reference values as defaults; measure them before
trusting a result.
"""

from __future__ import annotations

from collections import deque
import math

import numpy as np

from robbit_common import robot

RPM_PER_RAD_S = 60.0 / (2.0 * math.pi)

# CiA 402 statuswords the EPOS2 emulator uses (docs/hardware.md, recommended concrete words)
STATUSWORD_SWITCH_ON_DISABLED = 0x0140
STATUSWORD_OPERATION_ENABLED = 0x0137


def motor_rpm(flywheel_velocity: float, gear_ratio: float = robot.GEAR_RATIO) -> float:
    """Motor shaft speed [rpm] for a flywheel speed relative to the body [rad/s]."""
    return flywheel_velocity * gear_ratio * RPM_PER_RAD_S


def flywheel_velocity(velocity_rpm: float, gear_ratio: float = robot.GEAR_RATIO) -> float:
    """Flywheel speed relative to the body [rad/s] from the motor shaft speed [rpm]."""
    return velocity_rpm / (gear_ratio * RPM_PER_RAD_S)


def encoder_counts(
    theta: float, counts_per_revolution: int, gear_ratio: float = robot.GEAR_RATIO
) -> int:
    """Motor encoder position [counts] for the flywheel angle relative to the body θ [rad].

    An incremental encoder reports whole counts: floor of θ · gear_ratio · cpr / 2π.
    """
    return math.floor(theta * gear_ratio * counts_per_revolution / (2.0 * math.pi))


class Epos2Model:
    """EPOS2 current loop, torque output and encoder sampling for one motor.

    Parameters (units in the names where two meet):
    - torque_constant [N·m/A], motor side (EC 60 flat 100 W: 0.0534, docs/hardware.md [U]).
    - gear_ratio: motor turns per flywheel turn (2.4). Flywheel torque = current · kT · ratio.
    - current_limit_ma [mA]: the setpoint is clamped to ±limit (EPOS2 24/5: 5 A [U]).
    - current_time_constant [s]: first-order lag of the current loop (0.5 ms, docs/hardware.md
      gives 0.5-1 ms [U]); 0 gives an instantaneous loop.
    - current_slew_rate [mA/s] or None: optional rate limit on top of the lag.
    - max_speed_rpm [rpm] or None: above this motor speed the EPOS2 stops driving further in the
      direction of motion (the current-mode speed limit 0x6410/04, docs/hardware.md; how the real
      device limits is [U]); default the EC 60 flat no-load speed, 4300 rpm.
    - counts_per_revolution: quadrature counts per motor revolution. docs/hardware.md names no
      encoder for Robbit; 2000 = a 500-line encoder × 4 [U]. Hall sensors only would be 42
      (6 × 7 pole pairs).
    - velocity_window [s]: the velocity is the count difference over this window (5 ms).
    - sample_period [s]: the EPOS2 feedback is latched every 1 ms.
    - current_noise_ma [mA]: Gaussian noise on the reported current (0); seed for it.
    """

    def __init__(
        self,
        torque_constant: float = robot.TORQUE_CONSTANT,
        gear_ratio: float = robot.GEAR_RATIO,
        current_limit_ma: float = 5000.0,
        current_time_constant: float = 0.5e-3,
        current_slew_rate: float | None = None,
        max_speed_rpm: float | None = 4300.0,
        counts_per_revolution: int = robot.COUNTS_PER_REVOLUTION,
        velocity_window: float = 5e-3,
        sample_period: float = 1e-3,
        current_noise_ma: float = 0.0,
        seed: int | None = None,
    ) -> None:
        checks = {
            'torque_constant': torque_constant > 0,
            'gear_ratio': gear_ratio > 0,
            'current_limit_ma': current_limit_ma >= 0,
            'current_time_constant': current_time_constant >= 0,
            'current_slew_rate': current_slew_rate is None or current_slew_rate > 0,
            'max_speed_rpm': max_speed_rpm is None or max_speed_rpm > 0,
            'counts_per_revolution': int(counts_per_revolution) == counts_per_revolution
            and counts_per_revolution > 0,
            'sample_period': sample_period > 0,
            'velocity_window': velocity_window >= sample_period,
            'current_noise_ma': current_noise_ma >= 0,
        }
        bad = [name for name, ok in checks.items() if not ok]
        if bad:
            raise ValueError(f'invalid Epos2Model parameter(s): {", ".join(bad)}')
        self.torque_constant = float(torque_constant)
        self.gear_ratio = float(gear_ratio)
        self.current_limit_ma = float(current_limit_ma)
        self.current_time_constant = float(current_time_constant)
        self.current_slew_rate = current_slew_rate
        self.max_speed_rpm = max_speed_rpm
        self.counts_per_revolution = int(counts_per_revolution)
        self.sample_period = float(sample_period)
        self._sample_period_ns = max(1, round(sample_period * 1e9))
        self.window_samples = max(1, round(velocity_window / sample_period))
        self.current_noise_ma = float(current_noise_ma)
        self._rng = np.random.default_rng(seed)
        self.reset()

    def reset(self) -> None:
        """Power-up state: enabled, zero current, no samples yet, clock at 0."""
        self.enabled = True
        self.setpoint_ma = 0.0
        self.current_ma = 0.0  # actual current of the loop [mA]
        self._time_ns = 0  # integer clock: sample instants never slip by round-off
        self._samples_taken = 0
        self._counts = deque(maxlen=self.window_samples + 1)
        self._sample = (0, 0, 0, self.statusword)

    # -- commands -----------------------------------------------------------------------------

    def command(self, current_ma: float) -> None:
        """Current setpoint [mA, motor side] (object 0x2030); clamped to ±current_limit_ma."""
        limit = self.current_limit_ma
        self.setpoint_ma = min(max(float(current_ma), -limit), limit)

    def enable(self, enabled: bool = True) -> None:
        """Operation enabled (drives current) or switch-on disabled (current 0, free wheel)."""
        self.enabled = bool(enabled)

    @property
    def statusword(self) -> int:
        """CiA 402 statusword (0x6041): 0x0137 operation enabled, 0x0140 switch-on disabled."""
        return STATUSWORD_OPERATION_ENABLED if self.enabled else STATUSWORD_SWITCH_ON_DISABLED

    # -- time -----------------------------------------------------------------------------------

    def update(self, dt: float, theta: float, theta_dot: float) -> float:
        """Advance by dt [s] with the flywheel at θ [rad], θ̇ [rad/s] relative to the body.

        Runs the current loop, latches a feedback sample at each 1 ms instant passed, and
        returns the torque [N·m] the motor applies to the flywheel (the body gets −torque).
        """
        target = self.setpoint_ma if self.enabled else 0.0
        if self.max_speed_rpm is not None:
            rpm = motor_rpm(theta_dot, self.gear_ratio)
            if abs(rpm) > self.max_speed_rpm and target * rpm > 0.0:
                target = 0.0
        tau = self.current_time_constant
        if tau > 0.0:
            change = (target - self.current_ma) * -math.expm1(-dt / tau)
        else:
            change = target - self.current_ma
        if self.current_slew_rate is not None:
            max_change = self.current_slew_rate * dt
            change = min(max(change, -max_change), max_change)
        self.current_ma += change

        self._time_ns += round(dt * 1e9)
        # sample instants k·Ts on the integer nanosecond clock
        while (self._samples_taken + 1) * self._sample_period_ns <= self._time_ns:
            self._samples_taken += 1
            self._latch(theta)
        return self.torque

    @property
    def time(self) -> float:
        """Model clock [s] (sum of the update dt, kept in whole nanoseconds)."""
        return self._time_ns * 1e-9

    @property
    def torque(self) -> float:
        """Torque on the flywheel [N·m]: current · kT · gear ratio."""
        return self.current_ma * 1e-3 * self.torque_constant * self.gear_ratio

    def _latch(self, theta: float) -> None:
        counts = encoder_counts(theta, self.counts_per_revolution, self.gear_ratio)
        self._counts.append(counts)
        span = len(self._counts) - 1
        if span > 0:
            rev_per_s = (counts - self._counts[0]) / (
                self.counts_per_revolution * span * self.sample_period
            )
            velocity_rpm = round(rev_per_s * 60.0)
        else:
            velocity_rpm = 0
        current = self.current_ma
        if self.current_noise_ma > 0.0:
            current += self._rng.normal(0.0, self.current_noise_ma)
        self._sample = (counts, int(velocity_rpm), round(current), self.statusword)

    def sample(self) -> tuple[int, int, int, int]:
        """Latest 1 ms feedback: (position_counts, velocity_rpm, current_ma, statusword).

        Motor side: counts of the motor relative to the body (0x6064), rpm averaged over the
        velocity window (0x606C/0x2028), actual current in mA (0x6078), statusword (0x6041).
        """
        return self._sample

    @property
    def samples_taken(self) -> int:
        """How many feedback samples have been latched (new sample ⇔ this increased)."""
        return self._samples_taken


class PlatePosition:
    """Where the brake plate is, from the horn ``angle`` between ``release_angle`` and
    ``engage_angle`` [deg]: shared by :class:`ServoModel` and the compiled servo view."""

    @property
    def _progress(self) -> float:
        return (self.angle - self.release_angle) / (self.engage_angle - self.release_angle)

    @property
    def engaged(self) -> bool:
        """The plate is closed: the horn has reached (or passed) the engage angle."""
        return self._progress >= 1.0 - 1e-9

    @property
    def released(self) -> bool:
        """The plate is fully open: the horn is at (or beyond) the release angle."""
        return self._progress <= 1e-9


class ServoModel(PlatePosition):
    """Parallax standard servo moving the brake plate.

    Pulse width [µs] maps linearly to the horn angle [deg]: pulse_min_us → 0°, slope
    degrees_per_us (1000-2000 µs ↔ 0-180°, docs/hardware.md). Pulses outside
    [pulse_min_us, pulse_max_us] are clamped. A new pulse width takes effect at the next frame
    (frame_period, 20 ms; 0 = at once), then the horn turns towards it at speed_deg_per_s
    (60°/0.19 s, docs/hardware.md [U]). The plate is `engaged` once the horn reaches the engage
    angle, `released` once back at the release angle; `blocking` (plate in the pins' path)
    turns on at engaged and off at released.
    """

    def __init__(
        self,
        release_pulse_us: float = float(robot.SERVO_RELEASE_PULSE_US),
        engage_pulse_us: float = float(robot.SERVO_ENGAGE_PULSE_US),
        pulse_min_us: float = 1000.0,
        pulse_max_us: float = 2000.0,
        degrees_per_us: float = 0.18,
        speed_deg_per_s: float = 60.0 / 0.19,
        frame_period: float = robot.SERVO_FRAME_PERIOD,
    ) -> None:
        if not pulse_min_us < pulse_max_us:
            raise ValueError('need pulse_min_us < pulse_max_us')
        if not (
            pulse_min_us <= release_pulse_us <= pulse_max_us
            and pulse_min_us <= engage_pulse_us <= pulse_max_us
            and release_pulse_us != engage_pulse_us
        ):
            raise ValueError('release and engage pulses must differ and lie in the valid range')
        if not (degrees_per_us > 0 and speed_deg_per_s > 0 and frame_period >= 0):
            raise ValueError('degrees_per_us and speed_deg_per_s must be > 0, frame_period >= 0')
        self.pulse_min_us = float(pulse_min_us)
        self.pulse_max_us = float(pulse_max_us)
        self.release_pulse_us = float(release_pulse_us)
        self.engage_pulse_us = float(engage_pulse_us)
        self.degrees_per_us = float(degrees_per_us)
        self.speed_deg_per_s = float(speed_deg_per_s)
        self.frame_period = float(frame_period)
        self.release_angle = self.pulse_to_angle(release_pulse_us)
        self.engage_angle = self.pulse_to_angle(engage_pulse_us)
        self.reset()

    def reset(self) -> None:
        """Horn at the release angle, released, clock at 0."""
        self.time = 0.0
        self._frames = 0
        self.pulse_us = self.release_pulse_us  # pulse the servo is following
        self._pending_us: float | None = None
        self.angle = self.release_angle
        self.blocking = False

    def pulse_to_angle(self, pulse_us: float) -> float:
        """Horn angle [deg] for a pulse width [µs], clamped to the valid pulse range."""
        pulse = min(max(float(pulse_us), self.pulse_min_us), self.pulse_max_us)
        return (pulse - self.pulse_min_us) * self.degrees_per_us

    @property
    def travel_time(self) -> float:
        """Release → engage travel time [s] once moving (the frame wait not included)."""
        return abs(self.engage_angle - self.release_angle) / self.speed_deg_per_s

    def command(self, pulse_us: float) -> None:
        """New pulse width [µs]; clamped to [pulse_min_us, pulse_max_us], used from next frame."""
        pulse = min(max(float(pulse_us), self.pulse_min_us), self.pulse_max_us)
        if self.frame_period == 0.0:
            self.pulse_us, self._pending_us = pulse, None
        else:
            self._pending_us = pulse

    def update(self, dt: float) -> None:
        """Advance by dt [s]: take a pending pulse at a frame start, turn the horn."""
        remaining = dt
        while remaining > 0.0:
            chunk = remaining
            if self.frame_period > 0.0:
                to_frame = (self._frames + 1) * self.frame_period - self.time
                if to_frame <= 1e-12:
                    self._frames += 1
                    if self._pending_us is not None:
                        self.pulse_us, self._pending_us = self._pending_us, None
                    continue
                chunk = min(remaining, to_frame)
            self._turn(chunk)
            self.time += chunk
            remaining -= chunk
        if self.engaged:
            self.blocking = True
        elif self.released:
            self.blocking = False

    def _turn(self, dt: float) -> None:
        target = self.pulse_to_angle(self.pulse_us)
        step = self.speed_deg_per_s * dt
        delta = target - self.angle
        self.angle = target if abs(delta) <= step else self.angle + math.copysign(step, delta)
