"""The momentum-stored-impulse (MSI) cycle of the brake trigger, ROS-free and vectorised.

Paper Section II-C and Section V: a constant torque T charges the flywheel (eq 7); the impulse
the brake would transfer if it locked now is estimated from the encoder's relative speed,

    dζ = I_S·I_R/(I_S+I_R) · ω_rel                    (eqs 8-9 with ω_rel = φ̇_R − φ̇)

and when it reaches the impulse limit dζ_lim the brake is engaged, the torque goes to zero for
the hold time (0.1 s in the experiment), the brake is released after its own delay, and the
torque T is applied again.

One :class:`MsiCycle` runs ``n`` independent robots at once (numpy arrays of shape ``(n,)``):
a parameter sweep uses ``n=900`` at every physics step, so :meth:`MsiCycle.update` is a fixed
handful of array operations and no Python loop over robots. The brake_trigger node uses ``n=1``
at every encoder sample; one robot takes the same rule on Python floats (array operations on
length-1 arrays cost ~1 µs each), and test_msi checks the two paths agree sample by sample.

States per robot: CHARGING (torque T, brake released) → HOLD (torque 0, brake engaged until
``release_delay`` after the trigger, released afterwards) → CHARGING once ``hold_time`` has
passed since the trigger.

A brake that did not take the impulse (the estimate is still at or above the limit when the
hold ends: the lock failed, or the flywheel was driven past the limit meanwhile) is a *missed
lock*. Firing again at once would repeat it: the plate, sent back at ``release_delay``, is not out
of the pins' path yet when the next engage comes, and the robot would sit there braking every
``hold_time`` for ever (issue 13, seen after a graph stall). The robot is DISCHARGING instead
(torque −T, brake released) until the estimate is below half the limit, then CHARGING: the next
brake comes a charge later, with the plate back out, and transfers dζ_lim.

A fresh stance (after :meth:`MsiCycle.reset`: a stale encoder, ``~/enable``) whose first sample
is already at or above the limit does not brake at once: the flywheel was charged past the limit
while nobody watched, and that lock would throw an unknown, larger impulse. It is DISCHARGING
(torque −T, brake released) until the estimate falls below the limit, then CHARGING as usual, so
the next brake transfers dζ_lim. Zero torque would not do: a free flywheel keeps its absolute
speed (no bearing friction in the model, little on the robot), and ω_rel = ω_R − φ̇ only swings
with the body, so the robot could wait there for ever.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np

CHARGING = 0
HOLD = 1
DISCHARGING = 2  # the flywheel past the limit (fresh stance, missed lock): torque -T until below
# A missed lock discharges to this share of the limit before charging again (see above).
MISSED_RESUME = 0.5
# Time comparisons allow 1 ns: stamps are integer nanoseconds, and t - t_trigger of two
# stamped float times can land a rounding error short of an exact 0.05 s.
TIME_EPS = 1e-9


def impulse_gain(inertia_body: float, inertia_flywheel: float) -> float:
    """I_S·I_R/(I_S+I_R) [kg·m²]: impulse per unit relative speed (eqs 8-9).

    :param inertia_body: I_S, body moment of inertia about the CoM [kg·m²]
    :param inertia_flywheel: I_R, flywheel moment of inertia about its axis [kg·m²]
    :raises ValueError: for a non-positive or non-finite inertia
    """
    for name, value in (('inertia_body', inertia_body), ('inertia_flywheel', inertia_flywheel)):
        if not (math.isfinite(value) and value > 0.0):
            raise ValueError(f'{name} must be a positive finite inertia [kg*m^2], got {value}')
    return inertia_body * inertia_flywheel / (inertia_body + inertia_flywheel)


def _as_float_array(name: str, value) -> np.ndarray:
    array = np.asarray(value, dtype=float)
    if array.ndim > 1:
        raise ValueError(f'{name} must be a scalar or a 1-D array, got shape {array.shape}')
    if not np.all(np.isfinite(array)):
        raise ValueError(f'{name} must be finite, got {value}')
    return array


@dataclass(frozen=True)
class MsiParams:
    """Control β = {T, dζ_lim} and the cycle's timing; validated on construction.

    :param torque: T, torque while charging [N·m, flywheel side]; scalar or (n,) array
    :param impulse_limit: dζ_lim [N·m·s]; scalar or (n,) array, > 0
    :param hold_time: torque-off time after a trigger [s] (paper Section V: 0.1 s)
    :param release_delay: time from the trigger to the brake release command [s],
        at most ``hold_time`` (the brake must be open before the torque comes back)
    :param impulse_gain: I_S·I_R/(I_S+I_R) [kg·m²], see :func:`impulse_gain`
    :raises ValueError: with the reason, for any impossible value or combination
    """

    torque: float | np.ndarray = 0.16
    impulse_limit: float | np.ndarray = 0.058
    hold_time: float = 0.1
    release_delay: float = 0.08
    impulse_gain: float = 1.0e-3

    def __post_init__(self) -> None:
        torque = _as_float_array('torque', self.torque)
        limit = _as_float_array('impulse_limit', self.impulse_limit)
        if np.any(limit <= 0.0):
            raise ValueError(f'impulse_limit must be > 0 N*m*s, got {self.impulse_limit}')
        for name in ('hold_time', 'release_delay', 'impulse_gain'):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value)):
                raise ValueError(f'{name} must be a finite number, got {value!r}')
        if self.hold_time < 0.0:
            raise ValueError(f'hold_time must be >= 0 s, got {self.hold_time}')
        if self.release_delay < 0.0:
            raise ValueError(f'release_delay must be >= 0 s, got {self.release_delay}')
        if self.release_delay > self.hold_time:
            raise ValueError(
                f'release_delay {self.release_delay} s > hold_time {self.hold_time} s: the torque '
                'would come back while the brake still locks the flywheel'
            )
        if self.impulse_gain <= 0.0:
            raise ValueError(f'impulse_gain must be > 0 kg*m^2, got {self.impulse_gain}')
        try:
            np.broadcast_shapes(torque.shape, limit.shape)
        except ValueError:
            raise ValueError(
                f'torque shape {torque.shape} and impulse_limit shape {limit.shape} do not '
                'broadcast'
            ) from None

    @property
    def trigger_speed(self) -> np.ndarray:
        """Relative flywheel speed at which the brake fires, dζ_lim / gain [rad/s]."""
        return np.asarray(self.impulse_limit, dtype=float) / self.impulse_gain


@dataclass
class MsiOutput:
    """Result of one :meth:`MsiCycle.update`; arrays of shape (n,).

    torque [N·m] to command now; brake: engage command level (True = engaged); triggered: the
    brake fired at this update; impulse: dζ estimate at the last trigger [N·m·s]; stance_time:
    torque-on to trigger of the last trigger [s]; hop: triggers since reset; dzeta: the current
    impulse estimate [N·m·s]; phase: CHARGING (0), HOLD (1) or DISCHARGING (2); missed:
    missed locks since reset (a hold that ended with the estimate still at or above the limit).
    """

    torque: np.ndarray
    brake: np.ndarray
    triggered: np.ndarray
    impulse: np.ndarray
    stance_time: np.ndarray
    hop: np.ndarray
    dzeta: np.ndarray
    phase: np.ndarray
    missed: np.ndarray


class MsiCycle:
    """The MSI state machine for ``n`` robots; feed it (t, ω_rel) samples in time order."""

    def __init__(self, params: MsiParams, n: int = 1) -> None:
        if int(n) < 1:
            raise ValueError(f'n must be >= 1 robots, got {n}')
        self.n = int(n)
        self.params = params
        self.reset()

    @property
    def params(self) -> MsiParams:
        return self._params

    @params.setter
    def params(self, params: MsiParams) -> None:
        """Swap the control (takes effect at the next update; the phases are kept)."""
        n = self.n
        try:
            torque = np.broadcast_to(np.asarray(params.torque, dtype=float), (n,)).copy()
            limit = np.broadcast_to(np.asarray(params.impulse_limit, dtype=float), (n,)).copy()
        except ValueError:
            raise ValueError(
                f'torque/impulse_limit must be scalars or ({n},) arrays for n={n}'
            ) from None
        self._params = params
        self._torque = torque
        self._limit = limit
        self._gain = float(params.impulse_gain)
        self._hold = float(params.hold_time)
        self._release = float(params.release_delay)

    @property
    def torque(self) -> np.ndarray:
        """Charging torque per robot [N·m], shape (n,)."""
        return self._torque

    @property
    def impulse_limit(self) -> np.ndarray:
        """Impulse limit per robot [N·m·s], shape (n,)."""
        return self._limit

    def reset(self, keep_hops: bool = False) -> None:
        """Every robot back to CHARGING, torque-on time taken at the next update."""
        n = self.n
        self.phase = np.full(n, CHARGING, dtype=np.int8)
        self.t_charge = np.full(n, np.nan)  # torque-on time of the running stance [s]
        self.t_trigger = np.full(n, -np.inf)  # last trigger time [s]
        self._fresh = True  # the next update checks for a flywheel already past the limit
        self._discharging = False
        if not keep_hops or not hasattr(self, 'hop'):
            self.hop = np.zeros(n, dtype=np.int64)
            self.missed = np.zeros(n, dtype=np.int64)
        self._resume = self._limit.copy()  # DISCHARGING ends below this estimate [N*m*s]
        self.impulse = np.zeros(n)
        self.stance_time = np.zeros(n)

    def _discharge(self, t: float, dzeta: np.ndarray) -> None:
        """Fresh stances at or above the limit wait (DISCHARGING); below it they charge."""
        phase = self.phase
        if self._fresh:
            self._fresh = False
            past = (phase == CHARGING) & np.isnan(self.t_charge) & (dzeta >= self._limit)
            phase[past] = DISCHARGING
            self._resume[past] = self._limit[past]
        below = (phase == DISCHARGING) & (dzeta < self._resume)
        phase[below] = CHARGING
        self.t_charge[below] = t  # the stance starts when the torque comes on
        self._discharging = bool(np.any(phase == DISCHARGING))

    def update(self, t: float, omega_rel) -> MsiOutput:
        """Advance to time ``t`` with the sampled relative flywheel speed.

        :param t: sample time [s] (non-decreasing between calls)
        :param omega_rel: flywheel speed relative to the body [rad/s], float or (n,)
        :return: :class:`MsiOutput` for this sample
        """
        if self.n == 1:
            return self._update_one(t, omega_rel)
        return self._update_all(t, omega_rel)

    def _update_one(self, t: float, omega_rel) -> MsiOutput:
        """:meth:`_update_all` for one robot on Python floats: the same rule, step for step.

        The brake_trigger node runs it at every encoder sample, where the ~20 array operations
        of the vector path on length-1 arrays were the largest share of the node's CPU (27 µs
        a sample against ~5 µs here; test_msi checks both paths agree sample by sample).
        """
        if type(omega_rel) is not float:
            omega_rel = np.asarray(omega_rel, dtype=float).reshape(-1)[0].item()
        dzeta = self._gain * omega_rel
        if self._fresh or self._discharging:  # only after a reset or a missed lock
            self._discharge(t, np.full(1, dzeta))
        phase, t_charge, limit = self.phase, self.t_charge, self._limit[0]
        if math.isnan(t_charge[0]):  # torque-on time of a robot that has not started yet
            t_charge[0] = t
        since = t - self.t_trigger[0]
        ph = int(phase[0])
        if ph == HOLD and since >= self._hold - TIME_EPS:  # HOLD over: charging from here
            ph = CHARGING
            t_charge[0] = t
            if dzeta >= limit:  # the brake did not take the impulse: spin down, then charge
                ph = DISCHARGING
                self._resume[0] = MISSED_RESUME * limit
                self.missed[0] += 1
                self._discharging = True
        fired = ph == CHARGING and dzeta >= limit and math.isfinite(dzeta)
        if fired:
            ph = HOLD
            self.t_trigger[0] = t
            since = 0.0
            self.hop[0] += 1
            self.impulse[0] = dzeta
            self.stance_time[0] = t - t_charge[0]
        phase[0] = ph
        holding = ph == HOLD
        torque = 0.0 if holding else self._torque[0]
        if self._discharging and ph == DISCHARGING:
            torque = -torque
        return MsiOutput(
            torque=np.array((torque,)),
            brake=np.array((fired or (holding and since < self._release - TIME_EPS),)),
            triggered=np.array((fired,)),
            impulse=self.impulse.copy(),
            stance_time=self.stance_time.copy(),
            hop=self.hop.copy(),
            dzeta=np.array((dzeta,)),
            phase=phase.copy(),
            missed=self.missed.copy(),
        )

    def _update_all(self, t: float, omega_rel) -> MsiOutput:
        """:meth:`update` for ``n`` robots: a fixed handful of array operations."""
        dzeta = self._gain * np.asarray(omega_rel, dtype=float)
        if dzeta.shape != (self.n,):
            dzeta = np.broadcast_to(dzeta, (self.n,))
        phase = self.phase
        if self._fresh or self._discharging:  # only after a reset: no cost per sample
            self._discharge(t, dzeta)
        # Torque-on time of a robot that has not started yet is its first sample.
        np.copyto(self.t_charge, t, where=np.isnan(self.t_charge))
        since = t - self.t_trigger
        # HOLD over: back to CHARGING with the torque on from this sample.
        done = (phase == HOLD) & (since >= self._hold - TIME_EPS)
        if done.any():
            phase[done] = CHARGING
            self.t_charge[done] = t
            missed = done & (dzeta >= self._limit)
            if missed.any():  # the brake did not take the impulse: spin down, then charge
                phase[missed] = DISCHARGING
                self._resume[missed] = MISSED_RESUME * self._limit[missed]
                self.missed[missed] += 1
                self._discharging = True
        # Trigger: the first sample at or above the limit while charging.
        fired = (phase == CHARGING) & (dzeta >= self._limit)
        if fired.any():
            fired &= np.isfinite(dzeta)  # an inf sample is no speed: never a brake (issue 13)
        if fired.any():
            phase[fired] = HOLD
            self.t_trigger[fired] = t
            since = np.where(fired, 0.0, since)
            self.hop[fired] += 1
            self.impulse[fired] = dzeta[fired]
            self.stance_time[fired] = t - self.t_charge[fired]
        holding = phase == HOLD
        torque = np.where(holding, 0.0, self._torque)
        if self._discharging:
            slowing = phase == DISCHARGING
            torque[slowing] = -self._torque[slowing]
        return MsiOutput(
            torque=torque,
            brake=fired | (holding & (since < self._release - TIME_EPS)),
            triggered=fired,
            impulse=self.impulse.copy(),
            stance_time=self.stance_time.copy(),
            hop=self.hop.copy(),
            dzeta=np.array(dzeta),
            phase=phase.copy(),
            missed=self.missed.copy(),
        )
