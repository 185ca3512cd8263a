"""Time stepping of a batch of Robbits: off-centred disc + flywheel + brake, ROS-free.

Model (docs/design.md §2, paper Sections II-III): generalised coordinates q = (x, y, φ, θ), θ the
flywheel angle relative to the body, u = dq/dt. Kinetic energy
½ m (ẋ² + ẏ²) + ½ I_S φ̇² + ½ I_R (φ̇ + θ̇)² (flywheel axis at the CoM), so the mass matrix M is
constant. Generalised forces (0, −m g, 0, T): the motor torque T [N·m] acts +T on the flywheel
and −T on the body. In stance with sticking contact this reproduces eq 15.

Time stepping (semi-implicit Euler with velocity-level impulses, Moreau type):

    u⁺ = u + h M⁻¹ f + M⁻¹ W(q) Λ,     q⁺ = q + h u⁺,

with the contact active when the gap g(q) = y + σ_y(φ) ≤ 0 and Λ = (Λ_n, Λ_t) the exact
solution of the single-contact impulse problem (`contact.solve_contact`: unilateral normal,
Coulomb friction, ε = 0 in both directions). The contact Jacobians come from the contact
function σ (eq 1): W_n = (0, 1, σ_x, 0), W_t = (1, 0, −σ_y, 0).

Brake lock (eqs 7-9): a bilateral constraint θ̇⁺ = 0 solved jointly with the contact, by
eliminating it first: the locked free velocity conserves the angular momentum
I_S φ̇ + I_R (φ̇ + θ̇), and the contact then sees the locked body (rotational inverse inertia
1/(I_S + I_R) instead of 1/I_S). In flight this gives exactly eqs 8-9.

Energy: with T = 0 every step is non-increasing in total energy, exactly (up to round-off);
the proof is in docs/model.md and the property is tested.

The same code steps 1 or N robots: every state is a numpy array over the batch.

Backends: 'numba' (default) steps with the compiled kernels of `compiled.py` (the same
arithmetic, one robot at a time inside compiled code); 'numpy' is this module's array code,
kept as the reference the compiled path is tested against. `run(steps, torque, brake)` runs
many steps in one compiled call (the fast path of benches and one-robot runs); `step` costs
one kernel call per step. The foot is params.foot() (disc or ellipse, both compiled) unless a
`shape` is passed; a shape other than OffCentredDisc and Ellipse steps with numpy.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .contact import solve_contact
from .params import RobotParams
from .shape import Ellipse, OffCentredDisc

BACKENDS = ('numba', 'numpy')
_N_ROWS = 12  # compiled.N_ROWS, without importing numba for the numpy backend


class StepInfo(NamedTuple):
    """What happened in the last step, one entry per robot.

    normal_impulse, tangential_impulse [N·s]: contact impulses Λ_n ≥ 0 and Λ_t (along +x).
    in_contact: the contact carried a positive normal impulse in this step.
    brake_locked: the flywheel was locked to the body in this step.
    lock_impulse [N·m·s]: angular impulse the lock transferred to the body (dζ of eq 9 for
    the lock step; the small holding impulses while a servo brake stays locked); 0 when free.
    """

    normal_impulse: np.ndarray
    tangential_impulse: np.ndarray
    in_contact: np.ndarray
    brake_locked: np.ndarray
    lock_impulse: np.ndarray


class Simulator:
    """A batch of `n` robots with parameters `params`, all starting at rest.

    Units: positions m, angles rad, velocities m/s and rad/s, time s, torque N·m on the
    flywheel side (positive torque spins the flywheel up in +θ and rolls the body forward).
    `q` and `u` return read-only (n, 4) copies; use `set_state` to write.
    """

    def __init__(
        self, params: RobotParams | None = None, n: int = 1, shape=None, backend: str = 'numba'
    ) -> None:
        if backend not in BACKENDS:
            raise ValueError(f'backend must be one of {BACKENDS}, got {backend!r}')
        if params is None:
            params = RobotParams()
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 1:
            raise ValueError(f'n must be a positive integer, got {n!r}')
        self.params = params
        self.n = int(n)
        self.shape = shape if shape is not None else params.foot()
        p = params
        self._h = p.dt
        self._m = p.mass
        self._inv_m = 1.0 / p.mass
        self._I_S = p.body_inertia
        self._I_R = p.flywheel_inertia
        self._inv_IS = 1.0 / p.body_inertia
        self._inv_I_locked = 1.0 / (p.body_inertia + p.flywheel_inertia)
        self._lock_share = p.flywheel_inertia / (p.body_inertia + p.flywheel_inertia)
        self._th_gain = 1.0 / p.body_inertia + 1.0 / p.flywheel_inertia
        self._g = p.gravity
        self._hg = p.dt * p.gravity
        self._mu = p.friction
        self._servo = p.brake_model == 'servo'
        self._pin_pitch = 2.0 * math.pi / p.brake_pins
        self._travel_steps = round(p.servo_travel_time / p.dt)
        self._y_rest = self.shape.rest_height()
        # state: rows are coordinates, so each coordinate is one contiguous array; rows 0-3 q,
        # 4-7 u, 8-11 the brake state of the compiled kernels (compiled.py)
        self._state = np.zeros((_N_ROWS, self.n))
        self._q = self._state[0:4]
        self._u = self._state[4:8]
        if backend == 'numba' and not isinstance(self.shape, OffCentredDisc | Ellipse):
            backend = 'numpy'
        self.backend = backend
        self._kernels = None
        if backend == 'numba':
            from . import compiled

            self._kernels = compiled
            self._pp = compiled.physics_vector(params, self.shape)
            self._info = np.zeros((compiled.N_INFO, self.n))
            self._torque_buf = np.zeros(self.n)
            self._brake_buf = np.zeros(self.n, dtype=bool)
        self._y, self._phi, self._th = self._q[1], self._q[2], self._q[3]  # views, fixed
        self._rows_u = tuple(self._u)
        self._prev_brake = np.zeros(self.n, dtype=bool)
        self._plate = np.zeros(self.n, dtype=np.int64)  # servo plate, steps towards closed
        self._blocking = np.zeros(self.n, dtype=bool)  # plate in the pins' path
        self._locked = np.zeros(self.n, dtype=bool)  # a pin rests against the plate
        self._steps = 0
        self.solver_fallbacks = 0
        # read-only "nothing happened" arrays shared by the steps without a lock
        self._no_lock = np.zeros(self.n, dtype=bool)
        self._zero_impulse = np.zeros(self.n)
        self._no_lock.flags.writeable = False
        self._zero_impulse.flags.writeable = False
        self.reset()

    # -- state ---------------------------------------------------------------------------------

    def reset(self) -> None:
        """Back to rest: φ = 0, y = rest height (R − a; B − a), x = 0, still, brake open, t = 0."""
        self._state[:] = 0.0
        self._q[1] = self._y_rest
        self._prev_brake[:] = False
        self._plate[:] = 0
        self._blocking[:] = False
        self._locked[:] = False
        self._steps = 0
        zeros = np.zeros(self.n)
        no = np.zeros(self.n, dtype=bool)
        self.last = StepInfo(zeros, zeros.copy(), no, no.copy(), zeros.copy())

    def set_state(self, q, u, t: float | None = None) -> None:
        """Overwrite the state. q, u: (n, 4) or (4,) (broadcast to all robots), SI units.

        The brake state (plate, lock, last command) is left as it is.
        """
        q = np.broadcast_to(np.asarray(q, dtype=float), (self.n, 4))
        u = np.broadcast_to(np.asarray(u, dtype=float), (self.n, 4))
        self._q[:] = q.T
        self._u[:] = u.T
        if t is not None:
            self._steps = round(t / self._h)

    @property
    def t(self) -> float:
        """Simulated time [s] (step count times dt, so it does not accumulate round-off)."""
        return self._steps * self._h

    @property
    def q(self) -> np.ndarray:
        """(n, 4) positions (x [m], y [m], φ [rad], θ [rad]); a read-only copy."""
        out = self._q.T.copy()
        out.flags.writeable = False
        return out

    @property
    def u(self) -> np.ndarray:
        """(n, 4) velocities (ẋ, ẏ [m/s], φ̇, θ̇ [rad/s]); a read-only copy."""
        out = self._u.T.copy()
        out.flags.writeable = False
        return out

    @property
    def omega_rel(self) -> np.ndarray:
        """(n,) flywheel speed relative to the body θ̇ [rad/s] (= u[:, 3], a cheap copy)."""
        return self._u[3].copy()

    @property
    def plate_closed(self) -> np.ndarray:
        """(n,) servo model: the plate is in the pins' path (always False for 'ideal')."""
        if self._kernels is not None:
            return self._state[10] != 0.0
        return self._blocking.copy()

    def energy(self) -> np.ndarray:
        """(n,) total mechanical energy [J]; potential zero at the rest posture."""
        xd, yd, phid, thd = self._u
        omega_R = phid + thd
        return (
            0.5 * self._m * (xd * xd + yd * yd)
            + 0.5 * self._I_S * phid * phid
            + 0.5 * self._I_R * omega_R * omega_R
            + self._m * self._g * (self._q[1] - self._y_rest)
        )

    def angular_momentum(self) -> np.ndarray:
        """(n,) angular momentum about the CoM [N·m·s]: I_S φ̇ + I_R (φ̇ + θ̇)."""
        phid, thd = self._u[2], self._u[3]
        return self._I_S * phid + self._I_R * (phid + thd)

    # -- stepping ------------------------------------------------------------------------------

    def step(self, torque=0.0, brake=False) -> StepInfo:
        """Advance all robots by one dt.

        torque: float or (n,) [N·m], motor torque on the flywheel (−torque on the body).
        brake: bool or (n,) bool, the brake command level (True = engage).
        Returns the StepInfo, also kept as `self.last`.
        """
        if self._kernels is not None:
            return self._step_compiled(torque, brake)
        h = self._h
        torque = np.asarray(torque, dtype=float)
        brake = np.asarray(brake, dtype=bool)
        q, u = self._q, self._u
        y, phi, th = self._y, self._phi, self._th
        xd, yd, phid, thd = self._rows_u

        # free velocities: gravity and the internal motor torque
        hT = h * torque
        yd_f = yd - self._hg
        if hT.ndim == 0 and hT == 0.0:
            phid_f, thd_f = phid, thd  # nothing to add; saves two array operations
        else:
            phid_f = phid - self._inv_IS * hT
            thd_f = thd + self._th_gain * hT

        # which robots have the flywheel locked in this step
        if self._servo:
            lock, snap = self._servo_lock(brake, th, thd_f)
            any_lock = lock.any()
        else:
            snap = None
            if not brake.any():  # the common case: no command, nothing to compare
                lock, any_lock = None, False
                self._prev_brake[:] = False
            else:
                lock = brake & ~self._prev_brake
                np.copyto(self._prev_brake, brake)
                any_lock = lock.any()
        if any_lock:
            phid_f = phid_f + np.where(lock, self._lock_share * thd_f, 0.0)
            thd_f = np.where(lock, 0.0, thd_f)
            k_rot = np.where(lock, self._inv_I_locked, self._inv_IS)
            k_th = np.where(lock, 0.0, self._inv_IS)
        else:
            k_rot = k_th = self._inv_IS

        # contact at the start-of-step configuration: σ, gap, free contact velocity, Delassus
        sx, sy = self.shape.support(np.sin(phi), np.cos(phi))
        active = y + sy <= 0.0
        cn = yd_f + sx * phid_f
        ct = xd - sy * phid_f
        inv_m = self._inv_m
        Gnn = inv_m + k_rot * (sx * sx)
        Gtt = inv_m + k_rot * (sy * sy)
        Gnt = (-k_rot * sx) * sy
        det = inv_m * (Gnn + Gtt - inv_m)  # = Gnn·Gtt − Gnt², without the cancellation
        ln, lt, fallback = solve_contact(cn, ct, Gnn, Gnt, Gtt, self._mu, active, det)
        if fallback is not None:
            self.solver_fallbacks += int(fallback.sum())

        # apply impulses, then positions with the new velocities
        tau = sx * ln - sy * lt  # angular impulse of the contact about the CoM
        if any_lock:
            omega_R_before = phid + thd
        np.add(xd, inv_m * lt, out=u[0])
        np.add(yd_f, inv_m * ln, out=u[1])
        np.add(phid_f, k_rot * tau, out=u[2])
        np.subtract(thd_f, k_th * tau, out=u[3])
        q += h * u
        if snap is not None:
            np.copyto(q[3], snap[1], where=snap[0])

        if any_lock:
            # flywheel: I_R Δω_R = h T + λ_b; the body receives −λ_b
            lock_impulse = np.where(lock, hT - self._I_R * (u[2] + u[3] - omega_R_before), 0.0)
        else:
            lock, lock_impulse = self._no_lock, self._zero_impulse
        self._steps += 1
        self.last = StepInfo(ln, lt, ln > 0.0, lock, lock_impulse)
        return self.last

    def _controls(self, torque, brake):
        T, b = self._torque_buf, self._brake_buf
        T[:] = torque
        b[:] = brake
        return T, b

    def _info_to_last(self) -> StepInfo:
        info = self._info
        ln, lt = info[0].copy(), info[1].copy()
        self.last = StepInfo(ln, lt, ln > 0.0, info[2] != 0.0, info[3].copy())
        return self.last

    def _step_compiled(self, torque, brake) -> StepInfo:
        T, b = self._controls(torque, brake)
        self.solver_fallbacks += self._kernels.step_batch(self._state, self._pp, T, b, self._info)
        self._steps += 1
        return self._info_to_last()

    def run(self, steps: int, torque=0.0, brake=False) -> StepInfo:
        """`steps` steps with a fixed torque [N·m] and brake level (floats/bools or (n,)).

        The same as calling `step(torque, brake)` `steps` times; with backend 'numba' it is one
        compiled call. Returns the last step's StepInfo (also `self.last`).
        """
        steps = int(steps)
        if steps < 1:
            raise ValueError(f'steps must be >= 1, got {steps}')
        if self._kernels is None:
            for _ in range(steps):
                self.step(torque, brake)
            return self.last
        T, b = self._controls(torque, brake)
        self.solver_fallbacks += self._kernels.run_hold(
            self._state, self._pp, T, b, steps, self._info
        )
        self._steps += steps
        return self._info_to_last()

    def _servo_lock(self, brake, th, thd_f):
        """Servo brake: plate travel, pin catch, hold. Returns (lock mask, (snap mask, θ))."""
        n_travel = self._travel_steps
        brake = np.broadcast_to(brake, (self.n,))
        blocking = brake.copy() if n_travel == 0 else self._blocking
        # a pin reaches the plate when θ crosses (k + ½)·pitch during this step
        pitch = self._pin_pitch
        idx_now = np.floor(th / pitch - 0.5)
        idx_next = np.floor((th + self._h * thd_f) / pitch - 0.5)
        catch = blocking & ~self._locked & (idx_next != idx_now)
        lock = blocking & (self._locked | catch)
        np.copyto(self._locked, lock)
        snap_angle = (np.maximum(idx_now, idx_next) + 0.5) * pitch
        # plate moves one step towards the commanded side; the pins stay blocked until it
        # has fully opened again, and are blocked only once it has fully closed
        if n_travel > 0:
            plate = self._plate
            plate += np.where(brake, 1, -1)
            np.clip(plate, 0, n_travel, out=plate)
            self._blocking[:] = np.where(plate == n_travel, True, (plate != 0) & self._blocking)
        else:
            self._blocking[:] = brake
        return lock, (catch, snap_angle)
