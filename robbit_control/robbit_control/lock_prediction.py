"""The compensated brake trigger: the brake goes out early, the impulse at the lock is dζ_lim.

The paper's trigger (:class:`robbit_control.msi.MsiCycle`, eqs 8-9) engages the brake on the
first sample with dζ = I_S·I_R/(I_S+I_R)·ω_rel ≥ dζ_lim and cuts the torque at once. The brake
servo then needs a frame wait (0-20 ms) and the plate travel (57 ms) before the flywheel
locks, and ω_rel drifts with the torque off meanwhile: −5.7 … +8 % of dζ_lim at the lock in
lockstep. :class:`CompensatedCycle` predicts the lock and steers ω_rel onto the trigger speed
ω_lim = dζ_lim/gain at that instant:

- **lock time**: a servo command reaches the servo ``servo_latency`` after its sample, is taken
  at the next frame boundary (``servo_frame_period``, phase learnt from each lock, seen on the
  encoder as ω_rel dropping to zero) and closes the plate ``servo_travel_time`` later.
- **ramp**: ω_rel = z + M with M = ∫T dt/I_R the motor's known share (the commanded torques,
  delayed by ``torque_delay``) and z the rest (the body's drift); the slope s_z of z is an
  exponentially weighted least-squares fit (``ramp_window``, running sums) over the stance's
  samples, taken ``encoder_delay`` late (the encoder's lag, half the EPOS2 velocity window).
  The speed at the lock t_L with the torque cut now is

      ω_off = ω + (C(t) − C(t − encoder_delay − torque_delay))/I_R + s_z·(t_L − t + encoder_delay)

  with C the integral of the commanded torque (what is still in the pipe).
- **brake command** (armed): at the first sample reaching the servo in the middle half of a
  frame (a frame-phase error below a quarter frame still picks the predicted boundary) whose
  lock the full torque T would take past ω_lim with ``ARM_MARGIN`` to spare;
- **torque while armed**: the time-to-go law u = I_R·(ω_lim − ω_off)/(t_L − torque_delay − t),
  clamped to [0, T]: the torque still needed, spread over the time it can still act, so each
  sample corrects the previous samples' prediction errors;
- **torque cut** (the MSI trigger; HOLD and release then count from it as in the plain cycle):
  the last sample whose torque still acts before the lock.

The per-sample work is O(1) scalar arithmetic on top of the MsiCycle update (running sums,
a fixed ring of the last commands).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
import math

from robbit_common import robot
from robbit_control.msi import CHARGING, MsiCycle, MsiOutput, MsiParams

TRIGGERS = ('compensated', 'plain')
# Below this share of the speed before it, ω_rel has dropped at a lock.
LOCK_DROP = 0.5
# Brake commands reach the servo within this share of a frame from mid-frame, so a frame-phase
# error below (0.5 - FRAME_GUARD) frames still picks the predicted boundary.
FRAME_GUARD = 0.25
# The brake goes out for the first lock the full torque would reach the trigger speed this
# long before [s]: headroom for the steering torque (the ramp is extrapolated over ~80 ms).
ARM_MARGIN = 0.03
# The steering torque makes up what the lock lacks in this fraction of the time left (1/3):
# early, so that the last samples only trim.
STEER_GAIN = 3.0
# A new steering torque at most every STEER_HOLD s, and every STEER_HOLD_SHARE of the time it
# can still act (near the lock, at every sample): each change is a setpoint and an EPOS2
# command through the graph (realtime sends them on change), and a new value at every sample of
# the ~70 ms the plate travels made ~180 setpoints/s and +0.17 core over the plain trigger. The
# time-to-go law makes up a held value's error at the next change. ROS-free loop of the demo
# control, 60 s (/tmp study, lockstep delay 4): 181 -> 41 torque changes/s, lock impulse
# -0.47..+0.30 % -> -0.51..+0.49 %.
STEER_HOLD = 0.01
STEER_HOLD_SHARE = 0.25
# Samples of commanded torque kept (the delays above must lie within them).
HISTORY = 32
# A sample this share of the trigger speed off the fitted ramp is a step (a touchdown impact):
# the fit starts afresh.
RAMP_JUMP = 0.02
# Weight of a new frame-phase observation.
PHASE_GAIN = 0.5
# A lock is looked for this long after the brake command [s].
LOCK_WATCH = 0.2


@dataclass(frozen=True)
class CompensationParams:
    """Servo and sensing timing of the compensated trigger; validated on construction.

    :param servo_travel_time: plate travel release → engage [s] (sim: 18°/(60°/0.19 s) = 57 ms)
    :param servo_frame_period: the servo takes a new pulse width at frame boundaries this far
        apart [s] (Parallax standard servo: 20 ms); 0: at once
    :param servo_latency: a brake command's sample → the pulse width at the servo [s]
    :param encoder_delay: the encoder's relative speed lags the true one by this [s]
    :param torque_delay: a torque setpoint's sample → the torque at the flywheel [s]
    :param ramp_window: time constant of the exponentially weighted slope fit [s]
    :param inertia_flywheel: I_R [kg·m²], for the motor's share T/I_R of the ramp
    :raises ValueError: with the reason
    """

    servo_travel_time: float = 0.057
    servo_frame_period: float = robot.SERVO_FRAME_PERIOD
    servo_latency: float = 0.002
    encoder_delay: float = 0.0025
    torque_delay: float = 0.0025
    ramp_window: float = 0.015
    inertia_flywheel: float = robot.FLYWHEEL_INERTIA

    def __post_init__(self) -> None:
        for name in (
            'servo_travel_time',
            'servo_frame_period',
            'servo_latency',
            'encoder_delay',
            'torque_delay',
        ):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0.0):
                raise ValueError(f'{name} must be a finite time >= 0 s, got {value!r}')
        for name in ('ramp_window', 'inertia_flywheel'):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0.0):
                raise ValueError(f'{name} must be finite and > 0, got {value!r}')


class RampFit:
    """Exponentially weighted least-squares line through (t, y) samples, O(1) per sample.

    Weights decay as exp(−age/time_constant); times are kept relative to the first sample so
    the sums stay well conditioned over a stance.
    """

    __slots__ = ('count', 's0', 'sx', 'sxx', 'sxy', 'sy', 't0', 't_last', 'time_constant')

    def __init__(self, time_constant: float) -> None:
        self.time_constant = float(time_constant)
        self.clear()

    def clear(self) -> None:
        self.count = 0
        self.t0 = self.t_last = 0.0
        self.s0 = self.sx = self.sxx = self.sy = self.sxy = 0.0

    def add(self, t: float, y: float) -> None:
        if self.count == 0:
            self.t0 = t
        else:
            decay = math.exp((self.t_last - t) / self.time_constant)
            self.s0 *= decay
            self.sx *= decay
            self.sxx *= decay
            self.sy *= decay
            self.sxy *= decay
        x = t - self.t0
        self.s0 += 1.0
        self.sx += x
        self.sxx += x * x
        self.sy += y
        self.sxy += x * y
        self.t_last = t
        self.count += 1

    @property
    def span(self) -> float:
        """Time from the first to the last sample [s]."""
        return self.t_last - self.t0 if self.count else 0.0

    def residual(self, t: float, y: float) -> float:
        """y minus the fitted line at t (0 with fewer than two samples)."""
        if self.count < 2:
            return 0.0
        mean_x = self.sx / self.s0
        return y - self.sy / self.s0 - self.slope * (t - self.t0 - mean_x)

    @property
    def slope(self) -> float:
        """dy/dt of the fitted line (0 with fewer than two distinct times)."""
        den = self.s0 * self.sxx - self.sx * self.sx
        if den <= 0.0:
            return 0.0
        return (self.s0 * self.sxy - self.sx * self.sy) / den


class CompensatedCycle:
    """The MSI cycle of one robot with the brake command ahead of the torque cut.

    Same interface as ``MsiCycle(params, n=1)`` (``update(t, omega_rel)`` → :class:`MsiOutput`,
    ``reset``, ``params``). The inner MsiCycle runs the plain state machine: on the measured
    speed until the brake is armed (so it still fires, plain, when no prediction was made: a
    ramp too short to fit, or none reaching the limit), on the speed predicted at the lock once
    armed; its trigger is the torque cut, its HOLD and release count from there.
    While armed, ``MsiOutput.torque`` is the steering torque and ``MsiOutput.impulse`` (at the
    cut) the impulse predicted at the lock.
    """

    def __init__(self, params: MsiParams, compensation: CompensationParams) -> None:
        self._cycle = MsiCycle(params, n=1)
        self.frame_phase = 0.0  # frame boundaries at frame_phase + k*period [s], learnt
        self.locks_seen = 0
        self._history = deque(maxlen=HISTORY)  # (t, C(t)) of the last samples
        self.compensation = compensation
        self.params = params
        self.reset()

    def __getattr__(self, name):
        # everything else of the inner cycle (n, hop, phase, t_trigger, ...)
        if name.startswith('_'):
            raise AttributeError(name)
        return getattr(self._cycle, name)

    @property
    def params(self) -> MsiParams:
        return self._cycle.params

    @params.setter
    def params(self, params: MsiParams) -> None:
        self._cycle.params = params
        self._trigger_speed = float(params.trigger_speed)
        self._torque = float(self._cycle.torque[0])

    @property
    def compensation(self) -> CompensationParams:
        return self._compensation

    @compensation.setter
    def compensation(self, compensation: CompensationParams) -> None:
        self._compensation = c = compensation
        self._travel = float(c.servo_travel_time)
        self._frame = float(c.servo_frame_period)
        self._latency = float(c.servo_latency)
        self._sense = float(c.encoder_delay)
        self._act = float(c.torque_delay)
        self._inertia = float(c.inertia_flywheel)
        self._ramp_window = float(c.ramp_window)
        self._ramp = RampFit(c.ramp_window)
        self._armed = False

    @property
    def torque(self):
        return self._cycle.torque

    @property
    def impulse_limit(self):
        return self._cycle.impulse_limit

    @property
    def armed(self) -> bool:
        """The brake is commanded and the torque still steering."""
        return self._armed

    @property
    def lock_time(self) -> float:
        """Predicted lock of the running (or last) brake command [s]."""
        return self._lock_time

    def reset(self, keep_hops: bool = False) -> None:
        """A fresh stance (brake disarmed, ramp cleared); the learnt frame phase is kept."""
        self._cycle.reset(keep_hops=keep_hops)
        self._armed = False
        self._ramp.clear()
        self._history.clear()
        self._command = 0.0  # torque commanded at the last sample [N*m]
        self._impulse_of_command = 0.0  # C: integral of the commanded torque [N*m*s]
        self._lock_time = math.nan
        self._watch_until = -math.inf
        self._watch_peak = 0.0
        self._last_t = self._last_omega = 0.0
        self._steer_t = -math.inf

    # ------------------------------------------------------------------ prediction
    def lock_after(self, t: float) -> tuple[float, float]:
        """(lock time [s], time from the servo's receipt to the frame boundary [s]) of a brake
        command at ``t``."""
        ready = t + self._latency
        frame = self._frame
        if frame <= 0.0:
            return ready + self._travel, 0.0
        boundary = self.frame_phase + frame * math.ceil((ready - self.frame_phase) / frame)
        return boundary + self._travel, boundary - ready

    def _commanded_before(self, t: float) -> float:
        """C at time t [N*m*s] from the ring of the last samples (linear between them)."""
        history = self._history
        newer_t, newer_c = self._last_t, self._impulse_of_command
        for older_t, older_c in reversed(history):
            if older_t <= t:
                if newer_t <= older_t:
                    return older_c
                return older_c + (newer_c - older_c) * (t - older_t) / (newer_t - older_t)
            newer_t, newer_c = older_t, older_c
        return newer_c

    def _in_pipe(self, t: float) -> float:
        """ω_rel the commanded torque has still to add on top of the measured sample [rad/s]."""
        late = self._commanded_before(t - self._sense - self._act)
        return (self._impulse_of_command - late) / self._inertia

    def speed_at_lock(self, t: float, omega: float, lock_time: float) -> float:
        """ω_rel at ``lock_time`` [rad/s] with the torque cut at this sample."""
        drift = self._ramp.slope if self._ramp.span >= 0.5 * self._ramp_window else 0.0
        return omega + self._in_pipe(t) + drift * (lock_time - t + self._sense)

    def _arm_due(self, t: float, omega: float) -> bool:
        if self._ramp.span < self._ramp_window:
            return False
        lock, wait = self.lock_after(t)
        if abs(wait - 0.5 * self._frame) > FRAME_GUARD * self._frame:
            return False  # too near a frame boundary to know which one the servo takes
        acting = lock - self._act - t - ARM_MARGIN  # time the torque can still act
        full = self.speed_at_lock(t, omega, lock) + self._torque / self._inertia * acting
        if full < self._trigger_speed:
            return False
        self._lock_time = lock
        return True

    def _add_sample(self, t: float, omega: float) -> None:
        """z = ω − M of this sample into the ramp fit; a step off the line (a touchdown impact
        changes the body's speed at once) starts the fit afresh from this sample."""
        z = omega - self._commanded_before(t - self._sense - self._act) / self._inertia
        ramp = self._ramp
        if abs(ramp.residual(t, z)) > RAMP_JUMP * self._trigger_speed:
            ramp.clear()
        ramp.add(t, z)

    def _learn_phase(self, t: float, omega: float) -> None:
        """Watch for the lock: ω_rel falling below LOCK_DROP of its peak since the command."""
        if omega > self._watch_peak:
            self._watch_peak = omega
        level = LOCK_DROP * self._watch_peak
        if omega >= level or self._last_omega <= level:
            return
        # where the encoder crossed the level, less its lag: the lock
        dt = t - self._last_t
        crossing = t - dt * (level - omega) / (self._last_omega - omega)
        boundary = crossing - self._sense - self._travel
        self._watch_until = -math.inf
        self.locks_seen += 1
        frame = self._frame
        if frame <= 0.0:
            return
        error = (boundary - self.frame_phase + 0.5 * frame) % frame - 0.5 * frame
        self.frame_phase = (self.frame_phase + PHASE_GAIN * error) % frame

    # ------------------------------------------------------------------ cycle
    def update(self, t: float, omega_rel) -> MsiOutput:
        """Advance to ``t`` with the sampled relative speed [rad/s] (see MsiCycle.update)."""
        omega = float(omega_rel)
        # the command integral C up to this sample (the last command held since the last one)
        self._history.append((self._last_t, self._impulse_of_command))
        self._impulse_of_command += self._command * (t - self._last_t)
        self._last_t = t
        feed = omega
        steer = 0.0
        if self._armed:
            self._add_sample(t, omega)
            ahead = self.speed_at_lock(t, omega, self._lock_time)
            acting = self._lock_time - self._act - t
            last = acting < 0.5 * (t - self._history[-1][0])  # no later sample acts in time
            if last or omega < LOCK_DROP * self._watch_peak:  # or the lock came early
                feed = max(ahead, self._trigger_speed)
            else:
                feed = min(ahead, self._trigger_speed * (1.0 - 1e-12))
                needed = STEER_GAIN * (self._trigger_speed - ahead) * self._inertia / acting
                steer = min(max(needed, 0.0), self._torque)
                if t - self._steer_t < min(STEER_HOLD, STEER_HOLD_SHARE * acting):
                    steer = self._command  # held: the next change makes up the difference
                else:
                    self._steer_t = t
        out = self._cycle.update(t, feed)
        if out.triggered[0]:
            if not self._armed:  # fired plain: watch that brake's lock too
                self._watch_until = t + LOCK_WATCH
                self._watch_peak = omega
            self._armed = False
            self._ramp.clear()
        elif self._armed:
            out.brake[0] = True
            out.torque[0] = steer
        elif out.phase[0] == CHARGING:
            self._add_sample(t, omega)
            if self._arm_due(t, omega):
                self._armed = True
                self._watch_until = t + LOCK_WATCH
                self._watch_peak = omega
                out.brake[0] = True
        self._command = float(out.torque[0])
        if t <= self._watch_until:
            self._learn_phase(t, omega)
        self._last_omega = omega
        return out


def make_cycle(trigger: str, params: MsiParams, compensation: CompensationParams):
    """The brake_trigger's cycle: ``MsiCycle(params, 1)`` (plain) or CompensatedCycle."""
    if trigger == 'plain':
        return MsiCycle(params, n=1)
    if trigger == 'compensated':
        return CompensatedCycle(params, compensation)
    raise ValueError(f'trigger must be one of {TRIGGERS}, got {trigger!r}')
