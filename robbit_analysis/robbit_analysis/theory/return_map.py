"""Return map Gamma of the no-slip off-centred disc: one hop cycle (paper Sections II-III).

The Poincare section is the state just before take-off, z = (phi, phi_dot), rolling, with
the flywheel's relative speed at the impulse limit. One cycle for a control beta = (T, dzeta):

1. take-off: the brake locks the flywheel, the body gets the angular impulse dzeta (eqs 7-9,
   11); the contact must open (eq 6: the contact point leaves the ground);
2. flight: ballistic centre of mass, body rotation in closed form; the touchdown time is the
   first root of the gap g(t) = y + a cos(phi) - R (eqs 12-14), bracketed on a sample grid
   and refined by safeguarded Newton;
3. touchdown: inelastic, no-slip impact (eq 5, epsilon = 0); the impulse must push
   (P_N > 0) and stay inside the friction cone (|P_T| <= mu P_N);
4. stance: rolling under the motor torque (eq 15), integrated with RK4; the end is the time
   at which the transferred impulse I_S I_R/(I_S+I_R) omega_rel reaches dzeta (eqs 7-9),
   found by Newton on the length of the last partial RK4 step (not by a fixed step). The
   normal force must stay positive (bilateral constraint: else the ground would pull) and
   the friction ratio below mu.

Modelling decisions shared with robbit_sim (docs/design.md §2): translational mass is
RobotParams.mass (mass_model), flywheel axis at the centre of mass, torque T on the side of
`torque_reference` ('motor', the default, docs/fidelity.md: T is the motor torque and the
flywheel gets gear_ratio * T, as the motor driver converts it; 'flywheel': T acts on the
flywheel; every torque in and out of the
map and the fixed-point search is on that side), torque held at zero for `hold_time` after
the brake and *not* gated by contact (so a long flight already charges the flywheel;
`torque_gating='contact'` gives the paper's idealised "torque from touchdown" instead).
Angles follow docs/design.md §2: phi = 0 with the centre of mass below the disc centre, forward
rolling has phi_dot < 0, take-off angles of forward gaits < 0.

Foot shape (`shape`): the disc (eqs 10, 15) or an ellipse 'ellipse:A:B' (semi-axes A along the
body x axis, B along the body y axis; robbit_sim.physics.shape.Ellipse). The ellipse uses the
same cycle with the shape's contact function sigma(phi) and radius of curvature rho(phi) in
place of eq 10's closed forms (docs/model.md, "Other strictly convex feet"): stance
J_C phi_ddot + 1/2 J_C' phi_dot^2 + V' = -T with J_C = m |sigma|^2 + I_S, V = -m g sigma_y,
i.e. phi_ddot = -(T - m g sigma_x - m sigma_x rho phi_dot^2) / J_C; gap y + sigma_y(phi);
rolling CoM velocity (sigma_y, -sigma_x) phi_dot; advance over a stance the integral of
sigma_y dphi. The disc keeps its closed forms (so its results do not change).

Everything is vectorised over numpy arrays (states and controls broadcast together). Two
backends give the same results to round-off: 'numba' (default) runs each cell's cycle in
compiled code (theory/compiled.py), 'numpy' is the vectorised reference below. Units SI:
rad, rad/s, N*m, N*m*s, s, m, J.
"""

from dataclasses import dataclass, fields, replace
import functools
import math

import numpy as np

# Failure flags of one cycle (bit mask; 0 = a valid cycle).
NO_TAKEOFF = 1  # eq 6 fails: the impulse pushes the contact point into the ground
BRAKE_IN_FLIGHT = 2  # the impulse limit is reached before touchdown (torque on in flight)
IMPACT_PULLS = 4  # touchdown normal impulse <= 0
IMPACT_SLIPS = 8  # touchdown needs a friction impulse above mu * P_N
STANCE_PULLS = 16  # normal force < 0 during stance: the sim would lift off
STANCE_SLIPS = 32  # friction force above mu * lambda_N during stance
NO_BRAKE = 64  # impulse limit not reached within max_stance_time
INVALID_INPUT = 128  # non-finite state or non-positive control

FLAG_NAMES = {
    NO_TAKEOFF: 'no_takeoff',
    BRAKE_IN_FLIGHT: 'brake_in_flight',
    IMPACT_PULLS: 'pulling_ground',
    IMPACT_SLIPS: 'friction_above_mu',
    STANCE_PULLS: 'pulling_ground',
    STANCE_SLIPS: 'friction_above_mu',
    NO_BRAKE: 'no_brake',
    INVALID_INPUT: 'invalid',
}

# Flags after which the cycle cannot be continued at all (the others are admissibility checks
# of a cycle that the bilateral no-slip model can still compute).
FATAL = NO_TAKEOFF | BRAKE_IN_FLIGHT | IMPACT_PULLS | NO_BRAKE | INVALID_INPUT

# Side of the gear the map's torques are given on (as robbit_control.motor.TORQUE_REFERENCES).
TORQUE_REFERENCES = ('flywheel', 'motor')


def flag_reason(flags):
    """Name of the first failure in cycle order ('ok' for 0) for one integer flag mask."""
    flags = int(flags)
    if flags == 0:
        return 'ok'
    for bit in sorted(FLAG_NAMES):
        if flags & bit:
            return FLAG_NAMES[bit]
    return 'invalid'


@dataclass(frozen=True)
class MapParams:
    """Parameters of the return map (Table I defaults; prefer `from_robot(RobotParams())`).

    radius R, eccentricity a [m]; mass: translational mass [kg]; body_inertia I_S and
    flywheel_inertia I_R [kg*m^2]; gravity [m/s^2]; friction mu (admissibility check only:
    the map itself is no-slip); hold_time: torque off after the brake [s]; torque_gating
    'hold' (sim and stack) or 'contact' (torque from touchdown, paper's idealisation);
    step: RK4 step in stance [s]; max_stance_time [s]; flight_samples: gap samples used to
    bracket the first touchdown root; torque_reference 'motor' (default) or 'flywheel' (the
    side the map's torques are given on) with gear_ratio (motor turns per flywheel turn).
    """

    radius: float = 0.2
    eccentricity: float = 0.1
    mass: float = 0.974 + 0.431
    body_inertia: float = 3e-3
    flywheel_inertia: float = 1.5e-3
    gravity: float = 9.81
    friction: float = 1.0
    hold_time: float = 0.1
    torque_gating: str = 'hold'
    step: float = 1e-3
    max_stance_time: float = 5.0
    flight_samples: int = 64
    torque_reference: str = 'motor'
    gear_ratio: float = 2.4
    shape: str = 'disc'

    def __post_init__(self):
        from robbit_sim.physics.shape import parse_shape

        # the foot: 'disc' (radius, eccentricity) or 'ellipse:A:B' (radius unused)
        object.__setattr__(self, '_foot', parse_shape(self.shape, self.radius, self.eccentricity))
        if min(self.mass, self.body_inertia, self.flywheel_inertia, self.gravity) <= 0.0:
            raise ValueError('mass, inertias and gravity must be positive')
        if self.torque_gating not in ('hold', 'contact'):
            raise ValueError("torque_gating must be 'hold' or 'contact'")
        if self.hold_time < 0.0 or self.step <= 0.0:
            raise ValueError('hold_time must be >= 0 and step > 0')
        if self.torque_reference not in TORQUE_REFERENCES:
            raise ValueError(
                f'torque_reference must be one of {TORQUE_REFERENCES}, '
                f'got {self.torque_reference!r}'
            )
        if not self.gear_ratio > 0.0:
            raise ValueError(f'gear_ratio must be > 0, got {self.gear_ratio}')

    @property
    def foot(self):
        """The foot shape: robbit_sim.physics.shape.OffCentredDisc or Ellipse."""
        return self._foot

    @property
    def ellipse(self):
        """The foot is an ellipse (the map uses its contact function, not eq 10)."""
        return self._foot.kind == 'ellipse'

    @property
    def torque_scale(self):
        """Flywheel torque per unit of the map's torque: gear_ratio for 'motor', else 1."""
        return self.gear_ratio if self.torque_reference == 'motor' else 1.0

    @property
    def impulse_gain(self):
        """I_S I_R / (I_S + I_R) [kg*m^2]: transferred impulse per rad/s of omega_rel (eq 9)."""
        return (
            self.body_inertia * self.flywheel_inertia / (self.body_inertia + self.flywheel_inertia)
        )

    @classmethod
    def from_robot(cls, robot, **overrides):
        """Map parameters from a robbit_sim RobotParams, so both honour the same decisions.

        Uses robot.mass (which follows mass_model) and robot.gear_ratio; the torque side is
        not a physics parameter (the stack's nodes carry it), so pass torque_reference as an
        override ('motor' by default).
        """
        values = dict(
            radius=float(robot.radius),
            eccentricity=float(robot.eccentricity),
            mass=float(robot.mass),
            body_inertia=float(robot.body_inertia),
            flywheel_inertia=float(robot.flywheel_inertia),
            gravity=float(robot.gravity),
            friction=float(robot.friction),
            gear_ratio=float(robot.gear_ratio),
            shape=str(robot.shape),
        )
        values.update(overrides)
        return cls(**values)

    @classmethod
    def default(cls, **overrides):
        """`from_robot(RobotParams())` when robbit_sim is importable, else the Table I values."""
        try:
            from robbit_sim.physics import RobotParams
        except ImportError:
            return cls(**overrides)
        return cls.from_robot(RobotParams(), **overrides)

    def replace(self, **changes):
        return replace(self, **changes)

    def as_dict(self):
        return {f.name: getattr(self, f.name) for f in fields(self)}


def _sigma(phi, p):
    """(sigma_x, sigma_y, rho) [m] of the foot at phi: contact point from the CoM, and the
    radius of curvature there."""
    s, c = np.sin(phi), np.cos(phi)
    sx, sy = p.foot.support(s, c)
    return sx, sy, p.foot.curvature_radius(s, c)


def contact_inertia(phi, p):
    """J_C(phi) = m R^2 + m a^2 + I_S - 2 m R a cos(phi): body inertia about the contact point
    (any foot: m |sigma(phi)|^2 + I_S)."""
    if p.ellipse:
        sx, sy = p.foot.support(np.sin(phi), np.cos(phi))
        return p.mass * (sx * sx + sy * sy) + p.body_inertia
    return (
        p.mass * (p.radius**2 + p.eccentricity**2)
        + p.body_inertia
        - 2.0 * p.mass * p.radius * p.eccentricity * np.cos(phi)
    )


def posture_energy(phi, p):
    """m g a (1 - cos phi) [J]: potential energy of rolling posture phi above the rest posture
    (any foot: m g (-sigma_y(phi) - rest height))."""
    if p.ellipse:
        sy = p.foot.support(np.sin(phi), np.cos(phi))[1]
        return p.mass * p.gravity * (-sy - p.foot.rest_height())
    return p.mass * p.gravity * p.eccentricity * (1.0 - np.cos(phi))


def takeoff_energy(phi, phi_dot, p):
    """Take-off energy [J] of a rolling state (docs/design.md §2; flywheel excluded)."""
    return 0.5 * contact_inertia(phi, p) * phi_dot**2 + posture_energy(phi, p)


def rolling_velocity(phi, phi_dot, p):
    """Centre-of-mass velocity (x_dot, y_dot) [m/s] of the foot rolling without slip (eq 1):
    (sigma_y, -sigma_x) phi_dot."""
    if p.ellipse:
        sx, sy = p.foot.support(np.sin(phi), np.cos(phi))
        return phi_dot * sy, -sx * phi_dot
    a, r = p.eccentricity, p.radius
    return phi_dot * (a * np.cos(phi) - r), a * np.sin(phi) * phi_dot


def stance_acceleration(phi, phi_dot, torque, p):
    """phi_ddot [rad/s^2] of eq 15 (rolling under body torque -T); any foot:
    -(T - m g sigma_x - m sigma_x rho phi_dot^2) / J_C."""
    if p.ellipse:
        sx, sy, rho = _sigma(phi, p)
        m = p.mass
        j = m * (sx * sx + sy * sy) + p.body_inertia
        return -(torque - m * p.gravity * sx - m * sx * rho * phi_dot**2) / j
    a, r, m = p.eccentricity, p.radius, p.mass
    s = np.sin(phi)
    return -(torque + m * p.gravity * a * s + m * a * r * phi_dot**2 * s) / contact_inertia(phi, p)


def contact_force(phi, phi_dot, phi_ddot, p):
    """Ground force on the rolling foot (tangential, normal) [N] from the CoM acceleration."""
    if p.ellipse:
        sx, sy, rho = _sigma(phi, p)
        x_ddot = sy * phi_ddot + sx * phi_dot**2
        y_ddot = -sx * phi_ddot + (rho + sy) * phi_dot**2
        return p.mass * x_ddot, p.mass * (y_ddot + p.gravity)
    a, r, m = p.eccentricity, p.radius, p.mass
    s, c = np.sin(phi), np.cos(phi)
    x_ddot = phi_ddot * (a * c - r) - a * s * phi_dot**2
    y_ddot = a * s * phi_ddot + a * c * phi_dot**2
    return m * x_ddot, m * (y_ddot + p.gravity)


@dataclass
class MapResult:
    """One cycle per element. phi/phi_dot: the next pre-take-off state (rad, rad/s).

    flags: failure bit mask (0 = valid); flight_time, stance_time, period [s]; distance:
    CoM advance over the cycle [m]; touchdown_* : state at touchdown; impact_normal /
    impact_tangential [N*s]; min_normal_force [N] and max_friction_ratio over stance;
    omega_rel_touchdown [rad/s].
    """

    phi: np.ndarray
    phi_dot: np.ndarray
    flags: np.ndarray
    flight_time: np.ndarray
    stance_time: np.ndarray
    period: np.ndarray
    distance: np.ndarray
    touchdown_phi: np.ndarray
    touchdown_phi_dot_minus: np.ndarray
    touchdown_phi_dot_plus: np.ndarray
    impact_normal: np.ndarray
    impact_tangential: np.ndarray
    min_normal_force: np.ndarray
    max_friction_ratio: np.ndarray
    omega_rel_touchdown: np.ndarray

    @property
    def ok(self):
        return self.flags == 0

    @property
    def computable(self):
        """The no-slip map was evaluated (admissibility flags may still be set)."""
        return (self.flags & FATAL) == 0


def _flight_phi(t, phi0, rate0, alpha, t_on):
    """Body angle and rate in flight; body angular acceleration alpha from time t_on on."""
    late = np.maximum(t - t_on, 0.0)
    return phi0 + rate0 * t + 0.5 * alpha * late**2, rate0 + alpha * late


def _first_touchdown(phi0, rate0, alpha, t_on, y0, vy0, p):
    """First root t > 0 of the gap in flight (eq 12), all elements at once."""
    g, a, r = p.gravity, p.eccentricity, p.radius
    ellipse = p.ellipse

    def gap_and_rate(ph, rate, t):
        # gap y + sigma_y(phi) and its time derivative y_dot + sigma_x(phi) phi_dot
        y, vy = y0 + vy0 * t - 0.5 * g * t**2, vy0 - g * t
        if ellipse:
            sx, sy = p.foot.support(np.sin(ph), np.cos(ph))
            return y + sy, vy + sx * rate
        return y + a * np.cos(ph) - r, vy - a * np.sin(ph) * rate

    # Upper bound: the gap is at most y(t) + a - R (max sigma_y), <= 0 from t_max on.
    top = y0 + p.foot.lowest_support_y() if ellipse else y0 + a - r
    t_max = (vy0 + np.sqrt(vy0**2 + 2.0 * g * np.maximum(top, 0.0))) / g
    t_max = np.maximum(t_max, 1e-9)
    n = p.flight_samples
    frac = np.arange(1, n + 1) / n
    ts = t_max[:, None] * frac[None, :]
    ph, _ = _flight_phi(ts, phi0[:, None], rate0[:, None], alpha[:, None], t_on[:, None])
    if ellipse:
        gap = y0[:, None] + vy0[:, None] * ts - 0.5 * g * ts**2
        gap = gap + p.foot.support(np.sin(ph), np.cos(ph))[1]
    else:
        gap = y0[:, None] + vy0[:, None] * ts - 0.5 * g * ts**2 + a * np.cos(ph) - r
    below = gap <= 0.0
    below[:, -1] = True
    idx = np.argmax(below, axis=1)
    rows = np.arange(len(idx))
    hi = ts[rows, idx]
    lo = np.where(idx > 0, ts[rows, np.maximum(idx - 1, 0)], 0.0)
    t = hi.copy()
    done = np.zeros(t.shape, dtype=bool)
    for _ in range(40):
        ph, rate = _flight_phi(t, phi0, rate0, alpha, t_on)
        f, df = gap_and_rate(ph, rate, t)
        positive = f > 0.0
        lo = np.where(positive, t, lo)
        hi = np.where(positive, hi, t)
        with np.errstate(divide='ignore', invalid='ignore'):
            newton = t - f / df
        # A Newton step that does not move t is a root to the last bit (f = 0 at worst): kept.
        # (It lies on the bracket's edge, so the bracket test alone would bisect away from it.)
        exact = newton == t
        inside = (newton > lo) & (newton < hi) & np.isfinite(newton)
        t_new = np.where(exact, t, np.where(inside, newton, 0.5 * (lo + hi)))
        # An element stops once converged, so its result does not depend on the batch.
        converged = exact | (np.abs(t_new - t) <= 1e-15 + 1e-13 * t)
        t = np.where(done, t, t_new)
        done |= converged
        if done.all():
            break
    return t


def _rk4(phi, w, torque, h, p, k1w=None):
    if k1w is None:
        k1w = stance_acceleration(phi, w, torque, p)
    k2p = w + 0.5 * h * k1w
    k2w = stance_acceleration(phi + 0.5 * h * w, k2p, torque, p)
    k3p = w + 0.5 * h * k2w
    k3w = stance_acceleration(phi + 0.5 * h * k2p, k3p, torque, p)
    k4p = w + h * k3w
    k4w = stance_acceleration(phi + h * k3p, k4p, torque, p)
    return (
        phi + h / 6.0 * (w + 2.0 * k2p + 2.0 * k3p + k4p),
        w + h / 6.0 * (k1w + 2.0 * k2w + 2.0 * k3w + k4w),
    )


class _ContactMonitor:
    """Smallest normal force and largest friction ratio seen along the stance."""

    def __init__(self, n):
        self.min_normal = np.full(n, np.inf)
        self.max_ratio = np.zeros(n)

    def add(self, phi, w, acc, p, mask):
        tangential, normal = contact_force(phi, w, acc, p)
        with np.errstate(divide='ignore', invalid='ignore'):
            ratio = np.where(normal > 0.0, np.abs(tangential) / normal, np.inf)
        self.min_normal = np.where(mask, np.minimum(self.min_normal, normal), self.min_normal)
        self.max_ratio = np.where(mask, np.maximum(self.max_ratio, ratio), self.max_ratio)

    def add_at(self, idx, phi, w, acc, p):
        """Same for the elements idx (phi, w, acc hold those elements only)."""
        tangential, normal = contact_force(phi, w, acc, p)
        with np.errstate(divide='ignore', invalid='ignore'):
            ratio = np.where(normal > 0.0, np.abs(tangential) / normal, np.inf)
        self.min_normal[idx] = np.minimum(self.min_normal[idx], normal)
        self.max_ratio[idx] = np.maximum(self.max_ratio[idx], ratio)


class _Cycle:
    """Intermediate quantities of one cycle up to the start of the torque-on stance."""


def _takeoff_flight_impact(phi0, w0, torque, dzeta, p):
    """Steps 1-3 of the cycle plus the torque hold-off part of the stance."""
    c = _Cycle()
    n = phi0.size
    a, r, m = p.eccentricity, p.radius, p.mass
    i_s, i_r, k = p.body_inertia, p.flywheel_inertia, p.impulse_gain
    flags = np.zeros(n, dtype=np.int64)
    bad = ~(
        np.isfinite(phi0)
        & np.isfinite(w0)
        & np.isfinite(torque)
        & np.isfinite(dzeta)
        & (torque > 0.0)
        & (dzeta > 0.0)
    )
    flags[bad] |= INVALID_INPUT
    phi0 = np.where(bad, -0.5, phi0)
    w0 = np.where(bad, -1.0, w0)
    torque = np.where(bad, 0.1, torque)
    dzeta = np.where(bad, 0.05, dzeta)
    # from here on the torque is the flywheel's (the map's input is on torque_reference's side)
    torque = torque * p.torque_scale
    c.phi0, c.w0, c.torque, c.dzeta = phi0, w0, torque, dzeta

    # 1. Take-off (eqs 9, 11): the body turns back by dzeta / I_S; the flywheel, locked to it,
    # leaves with the same absolute speed.
    vx0, vy0 = rolling_velocity(phi0, w0, p)
    w_up = w0 + dzeta / i_s
    if p.ellipse:
        sx0, sy0 = p.foot.support(np.sin(phi0), np.cos(phi0))
        y0 = -sy0
        gap_rate = vy0 + sx0 * w_up  # eq 6
    else:
        y0 = r - a * np.cos(phi0)
        gap_rate = vy0 - a * np.sin(phi0) * w_up  # eq 6
    flags[~(gap_rate > 0.0)] |= NO_TAKEOFF

    # 2. Flight (eqs 12-14). Torque T on the body (-T) from t_on on, if not gated by contact.
    if p.torque_gating == 'hold':
        t_on = np.full(n, p.hold_time)
        alpha = -torque / i_s
    else:
        t_on = np.full(n, 1e9)
        alpha = np.zeros(n)
    t_f = _first_touchdown(phi0, w_up, alpha, t_on, y0, vy0, p)
    phi_td, w_td_minus = _flight_phi(t_f, phi0, w_up, alpha, t_on)
    vx_td, vy_td = vx0, vy0 - p.gravity * t_f
    flywheel_rate = w_up + torque / i_r * np.maximum(t_f - t_on, 0.0)  # absolute speed
    omega_td = flywheel_rate - w_td_minus
    flags[k * omega_td >= dzeta] |= BRAKE_IN_FLIGHT

    # 3. Touchdown (eq 5, epsilon = 0, no slip): angular momentum about the contact point.
    s_td, c_td = np.sin(phi_td), np.cos(phi_td)
    j_td = contact_inertia(phi_td, p)
    if p.ellipse:
        # moment of the CoM momentum about the contact point: (-sigma) x m v
        sx_td, sy_td = p.foot.support(s_td, c_td)
        w_td = (i_s * w_td_minus + m * (sy_td * vx_td - sx_td * vy_td)) / j_td
    else:
        w_td = (i_s * w_td_minus + m * (a * s_td * vy_td - (r - a * c_td) * vx_td)) / j_td
    vx_plus, vy_plus = rolling_velocity(phi_td, w_td, p)
    impact_n = m * (vy_plus - vy_td)
    impact_t = m * (vx_plus - vx_td)
    flags[~(impact_n > 0.0)] |= IMPACT_PULLS
    flags[np.abs(impact_t) > p.friction * np.maximum(impact_n, 0.0)] |= IMPACT_SLIPS

    # 4a. Stance, rest of the torque hold-off (torque 0): a segment of known length.
    hold_left = np.maximum(t_on - t_f, 0.0) if p.torque_gating == 'hold' else np.zeros(n)
    monitor = _ContactMonitor(n)
    live = (flags & FATAL) == 0
    zero = np.zeros(n)
    phi, w = phi_td, w_td
    monitor.add(
        phi, w, stance_acceleration(phi, w, np.where(hold_left > 0, 0.0, torque), p), p, live
    )
    # Each element splits its own hold-off into ceil(hold_left / step) equal RK4 steps.
    n_hold = np.ceil(hold_left / p.step)
    with np.errstate(divide='ignore', invalid='ignore'):
        h1 = np.where(n_hold > 0, hold_left / n_hold, 0.0)
    for i in range(int(np.max(n_hold, initial=0.0))):
        on = i < n_hold
        phi_new, w_new = _rk4(phi, w, zero, h1, p)
        phi, w = np.where(on, phi_new, phi), np.where(on, w_new, w)
        monitor.add(phi, w, stance_acceleration(phi, w, zero, p), p, live & on)
    c.vx0, c.t_f, c.phi_td, c.w_td_minus, c.w_td = vx0, t_f, phi_td, w_td_minus, w_td
    c.impact_n, c.impact_t, c.omega_td, c.flywheel_rate = (
        impact_n,
        impact_t,
        omega_td,
        flywheel_rate,
    )
    c.hold_left, c.phi_hold, c.w_hold = hold_left, phi, w
    c.flags, c.monitor = flags, monitor
    return c


def _charge(phi, w, torque, live, event, p, monitor, abort=None):
    """4b. Stance with torque until event(idx, tau, phi, w, acc) -> (value, rate) reaches >= 0.

    Fixed RK4 steps until the event value changes sign, then Newton on the length s of the
    last partial step. Elements that finish drop out of the arrays being stepped, so one
    long stance does not slow the batch down. abort(idx, phi, w) -> bool ends an element
    without reaching the event. Returns (phi, w, tau, reached) for all elements.
    """
    n = phi.size
    h = p.step
    phi_start, w_start, tau_start = phi.copy(), w.copy(), np.zeros(n)
    reached = np.zeros(n, dtype=bool)
    cur = np.flatnonzero(live)
    ph, ww, tq = phi[cur], w[cur], torque[cur]
    tau = np.zeros(cur.size)
    acc = stance_acceleration(ph, ww, tq, p)
    at_start = event(cur, tau, ph, ww, acc)[0] >= 0.0
    reached[cur[at_start]] = True
    keep = ~at_start
    cur, ph, ww, tq, tau, acc = cur[keep], ph[keep], ww[keep], tq[keep], tau[keep], acc[keep]
    max_steps = math.ceil(p.max_stance_time / h)
    for _ in range(max_steps):
        if cur.size == 0:
            break
        ph_new, ww_new = _rk4(ph, ww, tq, h, p, k1w=acc)
        acc_new = stance_acceleration(ph_new, ww_new, tq, p)
        crossed = event(cur, tau + h, ph_new, ww_new, acc_new)[0] >= 0.0
        stop = crossed.copy()
        if abort is not None:
            stop |= abort(cur, ph_new, ww_new)
        if stop.any():
            # The event lies inside this step for the elements that crossed: keep its start.
            done_idx = cur[crossed]
            phi_start[done_idx] = ph[crossed]
            w_start[done_idx] = ww[crossed]
            tau_start[done_idx] = tau[crossed]
            reached[done_idx] = True
            go = ~stop
            cur, ph, ww, tq, tau = cur[go], ph[go], ww[go], tq[go], tau[go]
            ph_new, ww_new, acc_new = ph_new[go], ww_new[go], acc_new[go]
        monitor.add_at(cur, ph_new, ww_new, acc_new, p)
        ph, ww, acc, tau = ph_new, ww_new, acc_new, tau + h
    # Newton on s in [0, h] for the reached elements; the rate from the event's time
    # derivative at the partial-step end is exact up to the RK4 local error.
    idx = np.flatnonzero(reached)
    ph0, ww0, tq, t0 = phi_start[idx], w_start[idx], torque[idx], tau_start[idx]
    value, rate = event(idx, t0, ph0, ww0, stance_acceleration(ph0, ww0, tq, p))
    with np.errstate(divide='ignore', invalid='ignore'):
        s = np.clip(np.nan_to_num(-value / rate), 0.0, h)
    done = np.zeros(s.shape, dtype=bool)
    for _ in range(8):
        ph_e, ww_e = _rk4(ph0, ww0, tq, s, p)
        value, rate = event(idx, t0 + s, ph_e, ww_e, stance_acceleration(ph_e, ww_e, tq, p))
        with np.errstate(divide='ignore', invalid='ignore'):
            s_new = np.clip(np.nan_to_num(s - value / rate), 0.0, h)
        # Per element: a converged step length stays (batch-independent results).
        converged = np.abs(s_new - s) <= 1e-16
        s = np.where(done, s, s_new)
        done |= converged
        if done.all():
            break
    ph_e, ww_e = _rk4(ph0, ww0, tq, s, p)
    monitor.add_at(idx, ph_e, ww_e, stance_acceleration(ph_e, ww_e, tq, p), p)
    phi_end, w_end, tau_end = phi.copy(), w.copy(), np.zeros(n)
    phi_end[idx], w_end[idx], tau_end[idx] = ph_e, ww_e, t0 + s
    return phi_end, w_end, tau_end, reached


def _finish(c, phi_e, w_e, tau, reached, p):
    flags, monitor = c.flags, c.monitor
    live = (flags & FATAL) == 0
    flags[live & ~reached] |= NO_BRAKE
    live = (flags & FATAL) == 0
    flags[live & (monitor.min_normal <= 0.0)] |= STANCE_PULLS
    flags[live & (monitor.max_ratio > p.friction)] |= STANCE_SLIPS
    stance_time = c.hold_left + tau
    # Rolling advance: dx/dphi = sigma_y (disc: a cos(phi) - R, in closed form).
    if p.ellipse:
        stance_dx = p.foot.roll_distance(c.phi_td, phi_e)
    else:
        stance_dx = p.eccentricity * (np.sin(phi_e) - np.sin(c.phi_td)) - p.radius * (
            phi_e - c.phi_td
        )
    nan_if_fatal = np.where((flags & FATAL) == 0, 1.0, np.nan)
    return MapResult(
        phi=phi_e * nan_if_fatal,
        phi_dot=w_e * nan_if_fatal,
        flags=flags,
        flight_time=c.t_f,
        stance_time=stance_time * nan_if_fatal,
        period=(c.t_f + stance_time) * nan_if_fatal,
        distance=(c.vx0 * c.t_f + stance_dx) * nan_if_fatal,
        touchdown_phi=c.phi_td,
        touchdown_phi_dot_minus=c.w_td_minus,
        touchdown_phi_dot_plus=c.w_td,
        impact_normal=c.impact_n,
        impact_tangential=c.impact_t,
        min_normal_force=monitor.min_normal,
        max_friction_ratio=monitor.max_ratio,
        omega_rel_touchdown=c.omega_td,
    )


def _as_arrays(*values):
    arrays = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in values))
    return [np.array(v, dtype=float).ravel() for v in arrays]


BACKENDS = ('numba', 'numpy')


def check_backend(backend):
    if backend not in BACKENDS:
        raise ValueError(f"backend must be 'numba' or 'numpy', got {backend!r}")
    return backend


def _kernels():
    """The compiled kernels (imported on first use: importing numba costs ~0.5 s)."""
    from robbit_analysis.theory import compiled

    return compiled


@functools.lru_cache(maxsize=32)
def kernel_params(p):
    """Parameter vector of the compiled kernels for MapParams p (read-only, cached)."""
    vector = _kernels().map_vector(p)
    vector.setflags(write=False)
    return vector


def _compiled_map(phi0, w0, torque, dzeta, p, mode):
    """Run the compiled cycle on flat float arrays; (MapResult, raw output rows)."""
    k = _kernels()
    out = np.empty((k.N_OUT, phi0.size))
    k.map_cells(phi0, w0, torque, dzeta, kernel_params(p), mode, out)
    result = MapResult(
        phi=out[k.O_PHI],
        phi_dot=out[k.O_PHI_DOT],
        flags=out[k.O_FLAGS].astype(np.int64),
        flight_time=out[k.O_FLIGHT],
        stance_time=out[k.O_STANCE],
        period=out[k.O_PERIOD],
        distance=out[k.O_DISTANCE],
        touchdown_phi=out[k.O_TD_PHI],
        touchdown_phi_dot_minus=out[k.O_TD_W_MINUS],
        touchdown_phi_dot_plus=out[k.O_TD_W_PLUS],
        impact_normal=out[k.O_IMPACT_N],
        impact_tangential=out[k.O_IMPACT_T],
        min_normal_force=out[k.O_MIN_NORMAL],
        max_friction_ratio=out[k.O_MAX_RATIO],
        omega_rel_touchdown=out[k.O_OMEGA_TD],
    )
    return result, out


def return_map(phi0, phi_dot0, torque, impulse_limit, params=None, backend='numba'):
    """One cycle Gamma(phi0, phi_dot0; T, dzeta_lim) for arrays that broadcast together.

    phi0 [rad], phi_dot0 [rad/s]: rolling state just before take-off; torque T [N*m] at the
    flywheel; impulse_limit dzeta_lim [N*m*s]. The stance ends when the transferred impulse
    would reach dzeta_lim (the controller's brake). Returns a MapResult (1-D arrays).
    backend: 'numba' (compiled, default) or 'numpy' (the reference).
    """
    p = MapParams.default() if params is None else params
    phi0, w0, torque, dzeta = _as_arrays(phi0, phi_dot0, torque, impulse_limit)
    if check_backend(backend) == 'numba':
        return _compiled_map(phi0, w0, torque, dzeta, p, _kernels().MODE_IMPULSE)[0]
    c = _takeoff_flight_impact(phi0, w0, torque, dzeta, p)
    k = p.impulse_gain
    charge_rate = c.torque / p.flywheel_inertia

    def impulse_reached(idx, tau, phi, w, acc):
        value = k * (c.flywheel_rate[idx] + charge_rate[idx] * tau - w) - c.dzeta[idx]
        return value, k * (charge_rate[idx] - acc)

    live = (c.flags & FATAL) == 0
    phi_e, w_e, tau, reached = _charge(
        c.phi_hold, c.w_hold, c.torque, live, impulse_reached, p, c.monitor
    )
    return _finish(c, phi_e, w_e, tau, reached, p)


def angle_section_map(phi0, phi_dot0, torque, impulse_limit, params=None, backend='numba'):
    """The paper's fixed-point cycle (eq 16): the stance stops when phi first comes back down
    to phi0, and the impulse the flywheel would then transfer is reported.

    Returns (MapResult, impulse [N*m*s] at that moment). A fixed point has
    result.phi_dot == phi_dot0 and impulse == impulse_limit.
    """
    p = MapParams.default() if params is None else params
    phi0, w0, torque, dzeta = _as_arrays(phi0, phi_dot0, torque, impulse_limit)
    if check_backend(backend) == 'numba':
        k = _kernels()
        result, out = _compiled_map(phi0, w0, torque, dzeta, p, k.MODE_ANGLE)
        return result, out[k.O_IMPULSE]
    c = _takeoff_flight_impact(phi0, w0, torque, dzeta, p)
    target = c.phi0

    def angle_reached(idx, tau, phi, w, acc):
        return target[idx] - phi, -w

    forward = np.zeros(target.size, dtype=bool)

    def turned_back(idx, phi, w):
        # Rolling back after a forward phase, short of phi0: the constant torque cannot
        # carry the body over the potential barrier to phi0 on this cycle.
        forward[idx] |= w < 0.0
        return forward[idx] & (w > 0.0)

    live = (c.flags & FATAL) == 0
    # Already past phi0 when the torque comes on: the section is not reached this way.
    behind = live & (c.phi_hold <= target)
    c.flags[behind] |= NO_BRAKE
    live &= ~behind
    phi_e, w_e, tau, reached = _charge(
        c.phi_hold, c.w_hold, c.torque, live, angle_reached, p, c.monitor, abort=turned_back
    )
    impulse = p.impulse_gain * (c.flywheel_rate + c.torque / p.flywheel_inertia * tau - w_e)
    result = _finish(c, phi_e, w_e, tau, reached, p)
    return result, np.where((result.flags & FATAL) == 0, impulse, np.nan)
