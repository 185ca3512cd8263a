"""Physics core: invariants and closed forms (paper eqs 8-9, 10, 15), no numbers from old runs."""

import math

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from robbit_sim.physics import RobotParams, Simulator, rolling_state, solve_contact
from robbit_sim.physics.simulator import BACKENDS

P = RobotParams()


def flight_state(y=5.0, xd=0.7, yd=1.5, phid=-3.0, thd=40.0, phi=0.3):
    return np.array([0.1, y, phi, 0.2]), np.array([xd, yd, phid, thd])


def contact_velocity(p, phi, u):
    """Normal and tangential velocity of the body point at the contact (eq 1 with eq 10)."""
    sx, sy = -p.eccentricity * np.sin(phi), p.eccentricity * np.cos(phi) - p.radius
    return u[..., 1] + sx * u[..., 2], u[..., 0] - sy * u[..., 2]


# -- rest, flight, brake --------------------------------------------------------------------------


@pytest.mark.parametrize('backend', BACKENDS)
def test_rest_posture_is_an_equilibrium(backend):
    sim = Simulator(P, backend=backend)
    for _ in range(2000):
        info = sim.step(0.0, False)
    np.testing.assert_allclose(sim.q, [[0.0, P.radius - P.eccentricity, 0.0, 0.0]], atol=1e-15)
    np.testing.assert_allclose(sim.u, 0.0, atol=1e-15)
    assert info.in_contact[0]
    # the contact carries the weight: Λ_n = m g dt
    assert info.normal_impulse[0] == pytest.approx(P.mass * P.gravity * P.dt, rel=1e-12)
    assert sim.t == pytest.approx(2000 * P.dt)
    assert sim.energy()[0] == pytest.approx(0.0, abs=1e-15)


@pytest.mark.parametrize('backend', BACKENDS)
def test_free_flight_is_a_parabola_and_conserves_angular_momentum(backend):
    sim = Simulator(P, backend=backend)
    q0, u0 = flight_state()
    sim.set_state(q0, u0)
    L0 = sim.angular_momentum()[0]
    h, g, T = P.dt, P.gravity, 0.2  # motor torque is internal: it must not change L
    steps = 2000
    ys, xs = [], []
    for _ in range(steps):
        info = sim.step(T, False)
        assert not info.in_contact[0]
        xs.append(sim.q[0, 0])
        ys.append(sim.q[0, 1])
        assert sim.angular_momentum()[0] == pytest.approx(L0, rel=1e-12, abs=1e-15)
    k = np.arange(1, steps + 1)
    t = k * h
    np.testing.assert_allclose(xs, q0[0] + u0[0] * t, rtol=0, atol=1e-12)
    # semi-implicit Euler puts the parabola exactly on y0 + v0 t − g t²/2 − g h t/2:
    # the same curvature −g/2, shifted by the scheme's O(h) velocity lag
    np.testing.assert_allclose(
        ys, q0[1] + u0[1] * t - 0.5 * g * t * t - 0.5 * g * h * t, atol=1e-11
    )
    assert (
        np.max(np.abs(ys - (q0[1] + u0[1] * t - 0.5 * g * t * t))) <= 0.5 * g * h * t[-1] + 1e-12
    )
    np.testing.assert_allclose(sim.u[0, 1], u0[1] - g * t[-1], atol=1e-12)
    # the torque splits as eq 7: body −T/I_S, flywheel (absolute) +T/I_R
    np.testing.assert_allclose(sim.u[0, 2], u0[2] - T * t[-1] / P.body_inertia, rtol=1e-11)
    omega_R = sim.u[0, 2] + sim.u[0, 3]
    np.testing.assert_allclose(omega_R, u0[2] + u0[3] + T * t[-1] / P.flywheel_inertia, rtol=1e-11)


@pytest.mark.parametrize('mass_model', ['total', 'body'])
@pytest.mark.parametrize('backend', BACKENDS)
def test_ideal_brake_in_flight_gives_eqs_8_and_9(mass_model, backend):
    p = P.replace(mass_model=mass_model)
    sim = Simulator(p, backend=backend)
    q0, u0 = flight_state(phid=-4.0, thd=58.0)
    sim.set_state(q0, u0)
    I_S, I_R = p.body_inertia, p.flywheel_inertia
    L0 = sim.angular_momentum()[0]
    E0 = sim.energy()[0]
    info = sim.step(0.0, True)
    phid_m, omega_R_m = u0[2], u0[2] + u0[3]
    phid_p = (phid_m * I_S + omega_R_m * I_R) / (I_S + I_R)  # eq 8
    u = sim.u[0]
    assert info.brake_locked[0] and not info.in_contact[0]
    assert u[2] == pytest.approx(phid_p, rel=1e-13)
    assert u[3] == 0.0
    assert info.lock_impulse[0] == pytest.approx(I_S * (phid_p - phid_m), rel=1e-12)  # eq 9
    assert info.lock_impulse[0] == pytest.approx(p.impulse_gain * u0[3], rel=1e-12)
    assert sim.angular_momentum()[0] == pytest.approx(L0, rel=1e-13)
    assert u[0] == u0[0] and u[1] == pytest.approx(u0[1] - p.gravity * p.dt, rel=1e-14)
    # inelastic lock: loses ½ I_S I_R/(I_S+I_R) θ̇², plus the scheme's −½ m g² h² of the step
    lost = E0 - sim.energy()[0]
    expected = 0.5 * p.impulse_gain * u0[3] ** 2 + 0.5 * p.mass * (p.gravity * p.dt) ** 2
    assert lost == pytest.approx(expected, rel=1e-9)
    # holding the command does not lock again: the flywheel is free right after
    info = sim.step(0.1, True)
    assert not info.brake_locked[0] and info.lock_impulse[0] == 0.0
    assert sim.u[0, 3] == pytest.approx(0.1 * p.dt * (1 / I_S + 1 / I_R), rel=1e-12)


@pytest.mark.parametrize('backend', BACKENDS)
def test_servo_brake_closes_after_travel_catches_next_pin_and_opens_after_travel(backend):
    p = P.replace(brake_model='servo')
    sim = Simulator(p, backend=backend)
    h, pitch = p.dt, 2 * math.pi / p.brake_pins
    n_travel = round(p.servo_travel_time / h)
    thd0 = 58.0
    q0, u0 = flight_state(y=20.0, yd=0.0, thd=thd0)
    q0[3] = 0.0
    sim.set_state(q0, u0)
    L0 = sim.angular_momentum()[0]
    # θ advances exactly k h θ̇ in flight without torque; the lock comes in the first step
    # after the plate has closed in which θ crosses a pin position (j + ½)·pitch
    pin = np.floor(np.arange(4000) * h * thd0 / pitch - 0.5)
    k_lock = next(k for k in range(n_travel, 3999) if pin[k + 1] != pin[k])
    for k in range(k_lock):
        info = sim.step(0.0, True)
        assert not info.brake_locked[0], k
    assert sim.plate_closed[0]
    info = sim.step(0.0, True)
    assert info.brake_locked[0]
    assert info.lock_impulse[0] == pytest.approx(p.impulse_gain * thd0, rel=1e-12)
    assert sim.u[0, 3] == 0.0
    assert sim.q[0, 3] == pytest.approx((pin[k_lock + 1] + 0.5) * pitch, rel=1e-12)
    assert sim.angular_momentum()[0] == pytest.approx(L0, rel=1e-13)
    # held while the command stays: torque cannot spin the flywheel
    for _ in range(100):
        info = sim.step(0.2, True)
        assert info.brake_locked[0] and sim.u[0, 3] == 0.0
    # released: still locked for the plate's travel time, then free
    for _ in range(n_travel):
        info = sim.step(0.2, False)
        assert info.brake_locked[0]
    info = sim.step(0.2, False)
    assert not info.brake_locked[0] and sim.u[0, 3] > 0.0
    assert not sim.plate_closed[0]


# -- stance ---------------------------------------------------------------------------------------


def eq15(p, torque):
    m, R, a, g, I_S = p.mass, p.radius, p.eccentricity, p.gravity, p.body_inertia

    def rhs(_t, z):
        s = math.sin(z[0])
        J_C = m * R * R + m * a * a + I_S - 2 * m * R * a * math.cos(z[0])
        return [z[1], -(torque + m * g * a * s + m * a * R * z[1] ** 2 * s) / J_C]

    return rhs


@pytest.mark.parametrize(('torque', 'phi0', 'phid0'), [(0.16, 0.0, -2.0), (0.3, 0.2, -4.0)])
@pytest.mark.parametrize('backend', BACKENDS)
def test_rolling_with_large_friction_follows_eq15(torque, phi0, phid0, backend):
    p = P.replace(friction=10.0)
    sim = Simulator(p, backend=backend)
    q0, u0 = rolling_state(p, phi0, phid0)
    sim.set_state(q0, u0)
    steps = round(1.0 / p.dt)
    phi = np.empty(steps + 1)
    phi[0] = phi0
    for k in range(steps):
        info = sim.step(torque, False)
        assert info.in_contact[0], f'left the ground at step {k}'
        phi[k + 1] = sim.q[0, 2]
    t = np.arange(steps + 1) * p.dt
    ref = solve_ivp(eq15(p, torque), (0, t[-1]), [phi0, phid0], t_eval=t, rtol=1e-10, atol=1e-12)
    rms = np.sqrt(np.mean((phi - ref.y[0]) ** 2))
    assert rms < 1e-3
    assert np.ptp(phi) > 0.3  # it really rolled


@pytest.mark.parametrize('backend', BACKENDS)
def test_slipping_contact_decelerates_at_mu_g_until_it_rolls(backend):
    # disc on its rest posture sliding forward without spin: Coulomb friction −μ m g slows the
    # CoM and spins the body until the contact point sticks, at t* = v0 / (μ g (1 + m d²/I_S))
    p = P.replace(friction=0.3)
    sim = Simulator(p, backend=backend)
    v0, d = 0.2, p.radius - p.eccentricity
    sim.set_state([0, d, 0, 0], [v0, 0, 0, 0])
    t_star = v0 / (p.friction * p.gravity * (1 + p.mass * d * d / p.body_inertia))
    slipping = []
    for _ in range(round(2 * t_star / p.dt)):
        phi_before = sim.q[0, 2]
        info = sim.step(0.0, False)
        ln, lt = info.normal_impulse[0], info.tangential_impulse[0]
        slipping.append(lt == pytest.approx(-p.friction * ln, rel=1e-12))
    n_slip = slipping.index(False)
    assert all(not s for s in slipping[n_slip:])  # once rolling, it sticks
    assert n_slip * p.dt == pytest.approx(t_star, rel=0.02)
    _, ct = contact_velocity(p, phi_before, sim.u[0])  # the configuration the step used
    assert abs(ct) < 1e-12


@pytest.mark.parametrize('backend', BACKENDS)
def test_passive_runs_never_gain_energy_over_20_s(backend):
    starts = [rolling_state(P, phi, phid) for phi, phid in [(0.5, 0.0), (-1.0, 2.0), (0.0, -9.0)]]
    q = np.array([s[0] for s in starts] + [[0.0, 0.4, 1.0, 0.0]])
    u = np.array([s[1] for s in starts] + [[0.5, 0.0, -5.0, 30.0]])  # dropped, spinning
    sim = Simulator(P, n=len(q), backend=backend)
    sim.set_state(q, u)
    E0 = sim.energy()
    prev = E0
    for k in range(round(20.0 / P.dt)):
        sim.step(0.0, False)
        if k % 10 == 9:
            E = sim.energy()
            assert np.all(prev + 1e-12 * (1 + prev) >= E), k
            prev = E
    assert np.all(prev <= E0)
    assert sim.solver_fallbacks == 0


@pytest.mark.parametrize('backend', BACKENDS)
def test_rest_posture_is_stable_under_small_perturbation(backend):
    sim = Simulator(P, n=2, backend=backend)
    q, u = rolling_state(P, [0.08, 0.0], [0.0, 0.6])
    sim.set_state(q, u)
    E0 = sim.energy()
    # bound from energy: m g a (1 − cos φ) ≤ E0
    phi_max = np.arccos(1 - E0 / (P.mass * P.gravity * P.eccentricity))
    phis = []
    for _ in range(round(4.0 / P.dt)):
        info = sim.step(0.0, False)
        assert info.in_contact.all()
        phis.append(sim.q[:, 2])
    phis = np.array(phis)
    assert np.all(np.abs(phis) <= phi_max + 1e-9)
    crossings = np.sum(np.diff(np.sign(phis), axis=0) != 0, axis=0)
    assert np.all(crossings >= 4)  # it keeps coming back through the rest angle
    assert np.all(np.abs(sim.q[:, 0]) < 2 * P.radius * phi_max)  # and does not roll away


# -- batch ----------------------------------------------------------------------------------------


@pytest.mark.parametrize('brake_model', ['ideal', 'servo'])
@pytest.mark.parametrize('backend', BACKENDS)
def test_batch_of_n_equals_n_single_runs(brake_model, backend):
    p = P.replace(brake_model=brake_model, servo_travel_time=0.01)
    rng = np.random.default_rng(7)
    n = 6
    q = np.zeros((n, 4))
    q[:, 2] = rng.uniform(-1, 1, n)
    q[:, 1] = p.radius - p.eccentricity * np.cos(q[:, 2]) + rng.uniform(-1e-4, 0.03, n)
    u = rng.normal(0, 1, (n, 4)) * [1, 1, 3, 30]
    torque = rng.uniform(0, 0.3, n)
    steps = 1500

    def run(sim, torque, index):
        sim.set_state(q[index], u[index])
        for k in range(steps):
            brake = (k // 300) % 2 == 1
            sim.step(torque, brake)
        return sim.q, sim.u

    qb, ub = run(Simulator(p, n, backend=backend), torque, slice(None))
    for i in range(n):
        qs, us = run(Simulator(p, 1, backend=backend), torque[i], slice(i, i + 1))
        np.testing.assert_allclose(qs[0], qb[i], rtol=0, atol=1e-12)
        np.testing.assert_allclose(us[0], ub[i], rtol=0, atol=1e-12)


# -- the paper's controller -----------------------------------------------------------------------


@pytest.mark.parametrize('backend', BACKENDS)
def test_impulse_limit_control_from_rest_hops_forward(backend):
    p = P
    sim = Simulator(p, backend=backend)
    torque, impulse_limit, hold_off = 0.16, 0.059, 0.1
    brake_time = None
    flights, brakes, in_air = 0, 0, False
    for _ in range(round(3.0 / p.dt)):
        if brake_time is None and p.impulse_gain * sim.u[0, 3] >= impulse_limit:
            brake_time, brakes = sim.t, brakes + 1
        if brake_time is not None and sim.t - brake_time >= hold_off:
            brake_time = None
        info = sim.step(0.0 if brake_time is not None else torque, brake_time is not None)
        if info.brake_locked[0]:
            assert info.lock_impulse[0] > 0.0  # backward spin: dζ > 0
        flights += (not info.in_contact[0]) and not in_air
        in_air = not info.in_contact[0]
    # the start is a transient (it rocks while the flywheel charges; a brake while rocked
    # back can push into the ground), so count flights rather than match them to brakes
    assert brakes >= 3
    assert flights >= 3
    assert sim.q[0, 0] > 0.1  # and it moved forward
    assert sim.solver_fallbacks == 0


# -- property tests -------------------------------------------------------------------------------

params_strategy = st.builds(
    RobotParams,
    friction=st.floats(0.0, 5.0),
    mass_model=st.sampled_from(['total', 'body']),
    body_inertia=st.floats(1e-3, 1e-2),
    flywheel_inertia=st.floats(5e-4, 5e-3),
    eccentricity=st.floats(0.02, 0.18),
)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    p=params_strategy,
    phi=st.floats(-math.pi, math.pi),
    gap=st.floats(-1e-3, 1e-3),
    vel=st.tuples(*[st.floats(-5.0, 5.0)] * 3),
    thd=st.floats(-100.0, 100.0),
    brake=st.booleans(),
)
@pytest.mark.parametrize('backend', BACKENDS)
def test_no_step_creates_energy_and_impulses_obey_coulomb(p, phi, gap, vel, thd, brake, backend):
    # Exact arithmetic gives E⁺ ≤ E for every step with T = 0 (docs/model.md): the tolerance is
    # round-off only, relative to the energies involved.
    sim = Simulator(p, backend=backend)
    y = p.radius - p.eccentricity * math.cos(phi) + gap
    u0 = np.array([vel[0], vel[1], vel[2], thd])
    sim.set_state([0.0, y, phi, 0.0], u0)
    E0 = sim.energy()[0]
    scale = E0 + 0.5 * p.mass * (vel[0] ** 2 + vel[1] ** 2) + 1.0
    info = sim.step(0.0, brake)
    assert sim.energy()[0] <= E0 + 1e-12 * scale
    ln, lt = info.normal_impulse[0], info.tangential_impulse[0]
    assert ln >= 0.0
    assert abs(lt) <= p.friction * ln * (1 + 1e-12) + 1e-15
    assert sim.solver_fallbacks == 0
    # the impulses solve the contact laws exactly at the start-of-step configuration
    cn, ct = contact_velocity(p, phi, sim.u[0])
    if ln > 0.0:
        assert abs(cn) <= 1e-9 * (1 + np.abs(u0).max())
        if abs(lt) < p.friction * ln * (1 - 1e-9):
            assert abs(ct) <= 1e-9 * (1 + np.abs(u0).max())
        elif lt != 0.0 and abs(ct) > 1e-9 * (1 + np.abs(u0).max()):
            assert np.sign(ct) == -np.sign(lt)  # friction opposes slip
    else:
        assert lt == 0.0
    assert info.brake_locked[0] == brake
    if brake:
        assert sim.u[0, 3] == 0.0


@settings(max_examples=200, deadline=None)
@given(
    cn=st.floats(-10, 10),
    ct=st.floats(-10, 10),
    g=st.tuples(st.floats(0.1, 50), st.floats(0.1, 50), st.floats(-0.99, 0.99)),
    mu=st.floats(0, 5),
)
def test_contact_solver_satisfies_the_contact_laws(cn, ct, g, mu):
    a, b, r = g
    Gnn, Gtt, Gnt = a, b, r * math.sqrt(a * b)  # any symmetric positive definite G
    ln, lt, fb = solve_contact(np.array([cn]), np.array([ct]), Gnn, Gnt, Gtt, mu, np.array([True]))
    ln, lt = ln[0], lt[0]
    assert fb is None
    cn_p = cn + Gnn * ln + Gnt * lt
    ct_p = ct + Gnt * ln + Gtt * lt
    tol = 1e-9 * (1 + abs(cn) + abs(ct))
    assert ln >= 0 and cn_p >= -tol and abs(ln * cn_p) <= tol * (1 + ln)
    assert abs(lt) <= mu * ln * (1 + 1e-12) + 1e-15
    assert lt * ct_p <= tol * (1 + abs(lt))  # no positive friction work
    if abs(lt) < mu * ln * (1 - 1e-9):
        assert abs(ct_p) <= tol


def test_contact_solver_picks_each_case():
    active = np.ones(4, dtype=bool)
    cn = np.array([1.0, -1.0, -1.0, -1.0])
    ct = np.array([0.0, 0.1, 5.0, -5.0])
    ln, lt, _ = solve_contact(cn, ct, 1.0, 0.0, 1.0, 0.5, active)  # decoupled G = identity
    np.testing.assert_allclose(ln, [0.0, 1.0, 1.0, 1.0])
    np.testing.assert_allclose(lt, [0.0, -0.1, -0.5, 0.5])


# -- parameters -----------------------------------------------------------------------------------


def test_defaults_are_table_one():
    assert (P.radius, P.eccentricity, P.body_mass, P.flywheel_mass) == (0.2, 0.1, 0.974, 0.431)
    assert (P.body_inertia, P.flywheel_inertia, P.gravity, P.friction) == (3e-3, 1.5e-3, 9.81, 1.0)
    assert (P.gear_ratio, P.dt, P.mass_model, P.brake_model, P.brake_pins) == (
        2.4,
        2e-4,
        'total',
        'ideal',
        3,
    )
    assert P.mass == pytest.approx(1.405)
    assert P.replace(mass_model='body').mass == 0.974
    assert P.impulse_gain == pytest.approx(1e-3)
    assert 0.01 < P.servo_travel_time < 0.3


@pytest.mark.parametrize(
    ('changes', 'word'),
    [
        ({'eccentricity': 0.2}, 'radius > eccentricity'),
        ({'eccentricity': 0.0}, 'radius > eccentricity'),
        ({'body_mass': 0.0}, 'body_mass'),
        ({'flywheel_inertia': -1e-3}, 'flywheel_inertia'),
        ({'friction': -0.1}, 'friction'),
        ({'dt': 0.0}, 'dt'),
        ({'dt': 0.02}, 'dt'),
        ({'mass_model': 'flywheel'}, 'mass_model'),
        ({'brake_model': 'magic'}, 'brake_model'),
        ({'brake_pins': 0}, 'brake_pins'),
        ({'servo_travel_time': -1.0}, 'servo_travel_time'),
        ({'radius': float('nan')}, 'radius'),
        ({'radius': '0.2'}, 'radius'),
    ],
)
def test_invalid_parameters_are_rejected_with_a_reason(changes, word):
    with pytest.raises(ValueError, match=word):
        RobotParams(**changes)


def test_from_dict_accepts_field_names_and_names_unknown_keys():
    p = RobotParams.from_dict({'friction': 2, 'brake_model': 'servo', 'dt': 1e-4})
    assert p.friction == 2.0 and isinstance(p.friction, float) and p.brake_model == 'servo'
    assert RobotParams.from_dict(p.to_dict()) == p
    with pytest.raises(ValueError, match=r'frction, radiuss'):
        RobotParams.from_dict({'frction': 1.0, 'radiuss': 0.2})


def test_simulator_rejects_bad_batch_size():
    with pytest.raises(ValueError):
        Simulator(P, n=0)


def test_simulator_rejects_an_unknown_backend():
    with pytest.raises(ValueError, match='backend'):
        Simulator(P, backend='cuda')
