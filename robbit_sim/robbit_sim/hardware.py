"""`SimulatedHardware`: the physics plus the EPOS2 and servo models, one control period at a time.

ROS-free; the sim_node translates messages and parameters into calls on it. Per control period
(1 ms, = the EPOS2 sample period) it runs `control_period / physics.dt` physics steps (5 by
default); in each step the EPOS2 model turns the last current setpoint into flywheel torque
(current-loop lag, speed limit, optional slew limit) and latches the encoder at the 1 ms
instants, the servo model turns the last pulse width into a plate angle, and the plate drives
the physics brake level.

Backends:
- 'numba' (default): the whole period (all physics steps with the device models in the loop)
  is one compiled call (`physics.compiled.hardware_period`); the device state lives in flat
  float64/int64 buffers, and `state()` / `feedback()` read a snapshot the kernel wrote at the
  period boundary (one `tolist()` each, no per-field numpy calls). `epos2` and `servo` are then
  views (`CompiledEpos2`, `CompiledServo`) that read and write those buffers and show the
  model's parameters.
- 'numpy': the reference, a Python loop over `Simulator.step` (numpy backend) and the
  `Epos2Model` / `ServoModel` classes of devices.py. Tests check both give the same feedback
  samples and states (test_hardware.py).
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np

from .devices import (
    STATUSWORD_OPERATION_ENABLED,
    STATUSWORD_SWITCH_ON_DISABLED,
    Epos2Model,
    PlatePosition,
    ServoModel,
)
from .physics import RobotParams, Simulator
from .sim_params import epos2_from, robot_params_from, servo_from

NS_PER_S = 1_000_000_000
BACKENDS = ('numba', 'numpy')


@dataclass(slots=True)
class PeriodState:
    """Ground truth at the end of a period plus what happened during the publish interval.

    Positions m and rad, velocities m/s and rad/s, impulses N·s summed over the interval,
    energy J (potential zero at rest).
    """

    x: float
    y: float
    phi: float
    x_dot: float
    y_dot: float
    phi_dot: float
    flywheel_angle: float
    flywheel_velocity: float
    in_contact: bool
    normal_impulse: float
    tangential_impulse: float
    brake_locked: bool
    energy: float


class SimulatedHardware:
    """Physics + EPOS2 + servo for one robot, advanced one control period at a time. ROS-free.

    Time is counted in whole periods (`period_index`) so it never drifts; `reset()` returns
    the robot to rest without touching the period count (sim time stays monotonic).
    `backend`: 'numba' (compiled period, default) or 'numpy' (the reference loop).
    """

    def __init__(
        self,
        params: RobotParams,
        epos2: Epos2Model,
        servo: ServoModel,
        control_period: float = 1e-3,
        backend: str = 'numba',
    ) -> None:
        if backend not in BACKENDS:
            raise ValueError(f'backend must be one of {BACKENDS}, got {backend!r}')
        steps = round(control_period / params.dt)
        if steps < 1 or abs(steps * params.dt - control_period) > 1e-9 * control_period:
            raise ValueError(
                f'control_period {control_period} s is not a whole number of dt {params.dt} s'
            )
        self.params = params
        self.backend = backend
        self.steps_per_period = steps
        self.control_period = control_period
        self.period_ns = round(control_period * NS_PER_S)
        self.sim = Simulator(params, n=1, backend=backend)
        self._servo_physics = params.brake_model == 'servo'
        self._engage_side = servo.engage_pulse_us > servo.release_pulse_us
        self._midpoint = 0.5 * (servo.engage_pulse_us + servo.release_pulse_us)
        self.period_index = 0
        self.resets = 0
        if backend == 'numba':
            self._compiled = _CompiledPeriod(self, epos2, servo)
            self.epos2 = self._compiled.epos2
            self.servo = self._compiled.servo
        else:
            self._compiled = None
            self.epos2 = epos2
            self.servo = servo
        self._clear_accumulators()

    # -- commands ---------------------------------------------------------------------------

    def command_current(self, current_ma: float) -> str:
        """Motor current setpoint [mA, motor side]; returns '' or what was wrong with it."""
        limit = self.epos2.current_limit_ma
        if not math.isfinite(current_ma):
            return f'current {current_ma} mA is not finite: ignored'
        problem = ''
        if abs(current_ma) > limit:
            problem = f'current {current_ma} mA beyond the limit +-{limit:g} mA: clamped'
        self.epos2.command(current_ma)
        return problem

    def command_pulse(self, pulse_us: float) -> str:
        """Servo pulse width [µs]; returns '' or why it was ignored."""
        low, high = self.servo.pulse_min_us, self.servo.pulse_max_us
        if not (math.isfinite(pulse_us) and low <= pulse_us <= high):
            return f'pulse width {pulse_us} us outside {low:g}-{high:g} us: ignored'
        self.servo.command(pulse_us)
        return ''

    # -- time -------------------------------------------------------------------------------

    @property
    def time_ns(self) -> int:
        """Sim time of the current period boundary [ns]."""
        return self.period_index * self.period_ns

    def _brake_level(self) -> bool:
        if self._servo_physics:
            # the physics moves the plate; it needs the side the servo is heading for
            pulse = self.servo.pulse_us
            return (pulse > self._midpoint) == self._engage_side
        return self.servo.blocking

    def advance(self) -> None:
        """Step the physics over one control period, with the device models in the loop."""
        if self._compiled is not None:
            self._compiled.advance()
            self.period_index += 1
            return
        sim, epos2, servo = self.sim, self.epos2, self.servo
        h = self.params.dt
        expected_samples = epos2.samples_taken + 1
        for _ in range(self.steps_per_period):
            q, u = sim.q[0], sim.u[0]
            torque = epos2.update(h, q[3], u[3])
            servo.update(h)
            info = sim.step(torque, self._brake_level())
            self._normal += info.normal_impulse[0]
            self._tangential += info.tangential_impulse[0]
            self._locked |= bool(info.brake_locked[0])
        if epos2.samples_taken < expected_samples:
            # the model's float clock ran a hair behind the period boundary: latch now
            epos2.update(1e-9, sim.q[0, 3], sim.u[0, 3])
        self.period_index += 1

    def _clear_accumulators(self) -> None:
        if self._compiled is not None:
            self._compiled.clear_accumulators()
        self._normal = 0.0
        self._tangential = 0.0
        self._locked = False

    def state(self) -> PeriodState:
        """Ground truth now; clears the impulse/lock accumulators of the publish interval."""
        if self._compiled is not None:
            return self._compiled.state()
        q, u = self.sim.q[0], self.sim.u[0]
        last = self.sim.last
        out = PeriodState(
            float(q[0]),
            float(q[1]),
            float(q[2]),
            float(u[0]),
            float(u[1]),
            float(u[2]),
            float(q[3]),
            float(u[3]),
            bool(last.in_contact[0]),
            float(self._normal),
            float(self._tangential),
            bool(self._locked),
            float(self.sim.energy()[0]),
        )
        self._clear_accumulators()
        return out

    def feedback(self) -> tuple[int, int, int, int]:
        """EPOS2 sample of the current boundary: (counts, rpm, mA, statusword)."""
        return self.epos2.sample()

    def reset(self) -> None:
        """Robot at rest, devices at power-up (zero current, plate open); time unchanged."""
        self.sim.reset()
        self.epos2.reset()
        self.servo.reset()
        if self._compiled is not None:
            self._compiled.snapshot()
        self._clear_accumulators()
        self.resets += 1

    def set_robot_state(self, q, u) -> str:
        """Devices at power-up and the robot at q = (x, y, phi, theta), u = their rates (SI);
        time unchanged. Returns '' or why the state was refused (then nothing changes)."""
        values = [float(v) for v in (*q, *u)]
        if len(values) != 8 or not all(math.isfinite(v) for v in values):
            return f'a state is 8 finite numbers (x, y, phi, theta and their rates), got {values}'
        gap = float(self.sim.shape.gap(values[1], values[2]))
        if gap < -1e-6:
            return (
                f'the foot would be {-gap * 1e3:.3f} mm below the ground (y {values[1]:g} m at '
                f'phi {values[2]:g} rad; on the ground y - gap = {values[1] - gap:.6f} m)'
            )
        self.reset()  # devices and brake state; counted as a reset
        self.sim.set_state(values[:4], values[4:])
        if self._compiled is not None:
            self._compiled.snapshot()
        return ''


def build_hardware(values: dict, backend: str = 'numba') -> SimulatedHardware:
    """SimulatedHardware from the sim_node parameter values (sim_params.SIM_SPECS names)."""
    params = robot_params_from(values)
    period = values['control_period']
    return SimulatedHardware(
        params,
        epos2_from(values, params.gear_ratio, period),
        servo_from(values),
        period,
        backend=backend,
    )


# -- the compiled period ----------------------------------------------------------------------


class _CompiledPeriod:
    """Buffers and calls of `compiled.hardware_period` for one SimulatedHardware."""

    def __init__(self, hw: SimulatedHardware, epos2: Epos2Model, servo: ServoModel) -> None:
        from .physics import compiled as k

        self.k = k
        self.hw = hw
        self.S = hw.sim._state
        self.pp = hw.sim._pp
        self.steps = hw.steps_per_period
        self.model = epos2
        window = epos2.window_samples
        self.dev = np.zeros(k.N_DEV)
        self.ints = np.zeros(k.I_RING + window + 1, dtype=np.int64)
        dp = np.zeros(k.N_DP)
        dp[k.E_TORQUE_CONSTANT] = epos2.torque_constant
        dp[k.E_GEAR] = epos2.gear_ratio
        dp[k.E_TAU] = epos2.current_time_constant
        dp[k.E_SLEW] = epos2.current_slew_rate or 0.0
        dp[k.E_MAX_RPM] = epos2.max_speed_rpm or 0.0
        dp[k.E_CPR] = epos2.counts_per_revolution
        dp[k.E_SAMPLE_PERIOD] = epos2.sample_period
        dp[k.E_SAMPLE_PERIOD_NS] = epos2._sample_period_ns
        dp[k.E_WINDOW] = window
        dp[k.E_DT_NS] = round(hw.params.dt * 1e9)
        dp[k.E_STATUS_ON] = STATUSWORD_OPERATION_ENABLED
        dp[k.E_STATUS_OFF] = STATUSWORD_SWITCH_ON_DISABLED
        dp[k.S_PULSE_MIN] = servo.pulse_min_us
        dp[k.S_PULSE_MAX] = servo.pulse_max_us
        dp[k.S_DEG_PER_US] = servo.degrees_per_us
        dp[k.S_SPEED] = servo.speed_deg_per_s
        dp[k.S_FRAME] = servo.frame_period
        dp[k.S_RELEASE_ANGLE] = servo.release_angle
        dp[k.S_ENGAGE_ANGLE] = servo.engage_angle
        dp[k.S_SERVO_PHYSICS] = 1.0 if hw._servo_physics else 0.0
        dp[k.S_MIDPOINT] = hw._midpoint
        dp[k.S_ENGAGE_SIDE] = 1.0 if hw._engage_side else 0.0
        self.dp = dp
        self.noise = epos2.current_noise_ma
        self.epos2 = CompiledEpos2(epos2, self)
        self.servo = CompiledServo(servo, self)
        self.epos2.reset()
        self.servo.reset()
        # the models may have been commanded before they were handed over
        self.dev[k.D_SETPOINT] = epos2.setpoint_ma
        self.dev[k.D_ENABLED] = 1.0 if epos2.enabled else 0.0
        self.dev[k.D_PULSE] = servo.pulse_us
        pending = servo._pending_us
        self.dev[k.D_PENDING] = math.nan if pending is None else pending
        self.snapshot()
        self._acc = slice(k.D_ACC_NORMAL, k.D_ACC_LOCKED + 1)
        self._view = slice(k.D_ACC_NORMAL, k.D_OUT + k.N_OUT)
        self._out0 = k.D_OUT - k.D_ACC_NORMAL
        self._fb = slice(k.I_FB_COUNTS, k.I_FB_STATUS + 1)

    def advance(self) -> None:
        k = self.k
        ints = self.ints
        before = ints[k.I_SAMPLES]
        fallbacks = k.hardware_period(self.S, self.pp, self.dev, self.dp, ints, self.steps)
        if fallbacks:
            self.hw.sim.solver_fallbacks += fallbacks
        self.hw.sim._steps += self.steps
        if self.noise > 0.0:
            # one draw per latched sample, as Epos2Model._latch does; the last one is reported
            draws = int(ints[k.I_SAMPLES] - before)
            if draws:
                noise = self.model._rng.normal(0.0, self.noise, draws)[-1]
                ints[k.I_FB_CURRENT] = round(self.dev[k.D_SAMPLE_CURRENT] + noise)

    def snapshot(self) -> None:
        self.k.snapshot(self.S, self.pp, self.dev, False)

    def clear_accumulators(self) -> None:
        self.dev[self._acc] = 0.0

    def state(self) -> PeriodState:
        v = self.dev[self._view].tolist()
        self.dev[self._acc] = 0.0
        o = self._out0
        return PeriodState(
            v[o],
            v[o + 1],
            v[o + 2],
            v[o + 3],
            v[o + 4],
            v[o + 5],
            v[o + 6],
            v[o + 7],
            v[o + 8] != 0.0,
            v[0],
            v[1],
            v[2] != 0.0,
            v[o + 12],
        )

    def sample(self) -> tuple[int, int, int, int]:
        return tuple(self.ints[self._fb].tolist())


class _ModelView:
    """Parameters come from the wrapped model; the state from the compiled buffers."""

    def __init__(self, model, period: _CompiledPeriod) -> None:
        object.__setattr__(self, 'model', model)
        object.__setattr__(self, '_p', period)

    def __getattr__(self, name):
        return getattr(self.model, name)


class CompiledEpos2(_ModelView):
    """Epos2Model interface over the compiled period's buffers (backend 'numba')."""

    def reset(self) -> None:
        """Power-up state: enabled, zero current, no samples yet, clock at 0."""
        p = self._p
        k = p.k
        dev, ints = p.dev, p.ints
        dev[k.D_SETPOINT] = 0.0
        dev[k.D_ENABLED] = 1.0
        dev[k.D_CURRENT] = 0.0
        dev[k.D_SAMPLE_CURRENT] = 0.0
        ints[: k.I_FRAMES] = 0  # clock and sample count (the servo's frame count stays)
        ints[k.I_FB_COUNTS :] = 0  # latched sample and the encoder ring
        ints[k.I_FB_STATUS] = STATUSWORD_OPERATION_ENABLED

    def command(self, current_ma: float) -> None:
        """Current setpoint [mA, motor side]; clamped to ±current_limit_ma."""
        limit = self.model.current_limit_ma
        self._p.dev[self._p.k.D_SETPOINT] = min(max(float(current_ma), -limit), limit)

    def enable(self, enabled: bool = True) -> None:
        self._p.dev[self._p.k.D_ENABLED] = 1.0 if enabled else 0.0

    @property
    def enabled(self) -> bool:
        return bool(self._p.dev[self._p.k.D_ENABLED] != 0.0)

    @property
    def setpoint_ma(self) -> float:
        return float(self._p.dev[self._p.k.D_SETPOINT])

    @property
    def current_ma(self) -> float:
        return float(self._p.dev[self._p.k.D_CURRENT])

    @property
    def statusword(self) -> int:
        return STATUSWORD_OPERATION_ENABLED if self.enabled else STATUSWORD_SWITCH_ON_DISABLED

    @property
    def time(self) -> float:
        return int(self._p.ints[self._p.k.I_TIME_NS]) * 1e-9

    @property
    def torque(self) -> float:
        return self.current_ma * 1e-3 * self.model.torque_constant * self.model.gear_ratio

    @property
    def samples_taken(self) -> int:
        return int(self._p.ints[self._p.k.I_SAMPLES])

    def sample(self) -> tuple[int, int, int, int]:
        return self._p.sample()


class CompiledServo(_ModelView, PlatePosition):
    """ServoModel interface over the compiled period's buffers (backend 'numba')."""

    def reset(self) -> None:
        """Horn at the release angle, released, clock at 0."""
        p = self._p
        k = p.k
        m = self.model
        p.dev[k.D_SERVO_TIME] = 0.0
        p.ints[k.I_FRAMES] = 0
        p.dev[k.D_PULSE] = m.release_pulse_us
        p.dev[k.D_PENDING] = math.nan
        p.dev[k.D_ANGLE] = m.release_angle
        p.dev[k.D_SERVO_BLOCKING] = 0.0

    def command(self, pulse_us: float) -> None:
        """New pulse width [µs]; clamped to the valid range, used from the next frame."""
        m = self.model
        k = self._p.k
        pulse = min(max(float(pulse_us), m.pulse_min_us), m.pulse_max_us)
        if m.frame_period == 0.0:
            self._p.dev[k.D_PULSE] = pulse
            self._p.dev[k.D_PENDING] = math.nan
        else:
            self._p.dev[k.D_PENDING] = pulse

    @property
    def pulse_us(self) -> float:
        return float(self._p.dev[self._p.k.D_PULSE])

    @property
    def angle(self) -> float:
        return float(self._p.dev[self._p.k.D_ANGLE])

    @property
    def blocking(self) -> bool:
        return bool(self._p.dev[self._p.k.D_SERVO_BLOCKING] != 0.0)

    @property
    def time(self) -> float:
        return float(self._p.dev[self._p.k.D_SERVO_TIME])
