"""The ellipse foot against closed forms: support point, rolling velocity, eq 15 generalised,
energy with T = 0, the disc as the A = B limit, compiled = numpy (docs/model.md)."""

import math

from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
import numpy as np
import pytest
from scipy.integrate import quad, solve_ivp

from robbit_sim.physics import RobotParams, Simulator, rolling_state
from robbit_sim.physics.shape import Ellipse, OffCentredDisc, check_shape_spec, parse_shape
from robbit_sim.physics.simulator import BACKENDS

ELLIPSES = ('ellipse:0.24:0.18', 'ellipse:0.18:0.22', 'ellipse:0.3:0.15')


@st.composite
def ellipses(draw):
    """Valid ellipses: B > a > 0 and A^2 > B (B - a) (a stable rest posture)."""
    B = draw(st.floats(0.1, 0.3))
    a = draw(st.floats(0.02, 0.09))
    A = draw(st.floats(math.sqrt(B * (B - a)) * 1.05, 0.4))
    return Ellipse(A, B, a)


def rotate(phi, x, y):
    c, s = np.cos(phi), np.sin(phi)
    return c * x - s * y, s * x + c * y


@settings(max_examples=200, deadline=None)
@given(shape=ellipses(), phi=st.floats(-math.pi, math.pi))
def test_support_is_the_lowest_point_with_the_ground_normal(shape, phi):
    A, B = shape.semi_axes
    a = shape.eccentricity
    sx, sy = shape.support(np.sin(phi), np.cos(phi))
    # in the body frame, from the ellipse's centre (a above the CoM at rest)
    bx, by = rotate(-phi, sx, sy)
    by = by - a
    assert bx * bx / (A * A) + by * by / (B * B) == pytest.approx(1.0, abs=1e-12)
    nx, ny = rotate(phi, bx / (A * A), by / (B * B))  # outward normal in the world frame
    assert abs(nx) <= 1e-12 * math.hypot(nx, ny)
    assert ny < 0.0
    # no boundary point is lower (dense parametrisation)
    t = np.linspace(0.0, 2.0 * np.pi, 4001)
    _, ey = rotate(phi, A * np.cos(t), B * np.sin(t) + a)
    assert sy <= ey.min() + 1e-12
    assert sy >= ey.min() - 1e-6


@settings(max_examples=100, deadline=None)
@given(shape=ellipses(), phi=st.floats(-3.0, 3.0))
def test_support_derivative_and_curvature_match_finite_differences(shape, phi):
    h = 1e-6

    def sigma(p):
        return np.array(shape.support(np.sin(p), np.cos(p)))

    d = (sigma(phi + h) - sigma(phi - h)) / (2 * h)
    dx, dy = shape.support_derivative(phi)
    np.testing.assert_allclose([dx, dy], d, atol=1e-7)
    assert dy == pytest.approx(shape.support(math.sin(phi), math.cos(phi))[0], abs=1e-15)
    # rho = A^2 B^2 / k^3 is the curvature radius of x = A cos t, y = B sin t at the contact
    A, B = shape.semi_axes
    sx, sy = shape.support(math.sin(phi), math.cos(phi))
    bx, by = rotate(-phi, sx, sy)
    t = math.atan2((by - shape.eccentricity) / B, bx / A)
    speed = math.hypot(A * math.sin(t), B * math.cos(t))
    assert shape.curvature_radius(math.sin(phi), math.cos(phi)) == pytest.approx(
        speed**3 / (A * B), rel=1e-9
    )


@settings(max_examples=50, deadline=None)
@given(shape=ellipses(), phi0=st.floats(-1.5, 1.5), dphi=st.floats(-2.0, 2.0))
# a 3:1 ellipse (the paper's Fig 3 flat ones) over 2 rad: one Gauss panel was 2.1e-10 m off
@example(shape=Ellipse(0.375, 0.125, 0.0625), phi0=1.0, dphi=-2.0)
def test_roll_distance_is_the_integral_of_sigma_y(shape, phi0, dphi):
    ref = quad(
        lambda p: shape.support(math.sin(p), math.cos(p))[1],
        phi0,
        phi0 + dphi,
        epsabs=1e-14,
        epsrel=1e-13,
        limit=200,
    )[0]
    assert shape.roll_distance(phi0, phi0 + dphi) == pytest.approx(ref, abs=1e-12)
    # the same over an array of intervals (each its own panel count)
    starts = np.array([phi0, phi0, 0.0])
    ends = np.array([phi0 + dphi, phi0 + 0.1 * dphi, 0.0])
    one_by_one = [shape.roll_distance(a, b) for a, b in zip(starts, ends, strict=True)]
    np.testing.assert_allclose(shape.roll_distance(starts, ends), one_by_one, rtol=0, atol=1e-15)


def eq15(p, shape, torque):
    """Rolling ODE of any foot: J phi'' + 1/2 J' phi'^2 + V' = -T (docs/model.md)."""
    m = p.mass

    def f(_t, z):
        phi, w = z
        s, c = math.sin(phi), math.cos(phi)
        sx, sy = shape.support(s, c)
        rho = shape.curvature_radius(s, c)
        J = m * (sx * sx + sy * sy) + p.body_inertia
        return [w, -(torque - m * p.gravity * sx - m * sx * rho * w * w) / J]

    return f


def energy(p, shape, phi, w):
    sx, sy = shape.support(np.sin(phi), np.cos(phi))
    J = p.mass * (sx * sx + sy * sy) + p.body_inertia
    return 0.5 * J * w * w + p.mass * p.gravity * (-sy - shape.rest_height())


@pytest.mark.parametrize('spec', ELLIPSES)
def test_rolling_ode_conserves_energy_and_h(spec):
    p = RobotParams(shape=spec)
    shape = p.foot()
    for torque in (0.0, 0.2):
        sol = solve_ivp(eq15(p, shape, torque), (0, 1.0), [0.3, -3.0], rtol=1e-12, atol=1e-12)
        h = energy(p, shape, sol.y[0], sol.y[1]) + torque * sol.y[0]  # eq 15's invariant
        assert np.ptp(h) < 1e-9
        assert np.ptp(sol.y[0]) > 0.2


def rolling_error(p, phi0=0.2, w0=-3.0, torque=0.16, backend='numba'):
    """RMS difference [rad] of phi over 1 s between the stepper and the rolling ODE; asserts
    that the contact holds and, every 50 steps, that its body point does not move."""
    shape = p.foot()
    sim = Simulator(p, backend=backend)
    sim.set_state(*rolling_state(p, phi0, w0))
    steps = round(1.0 / p.dt)
    phi = np.empty(steps + 1)
    phi[0] = phi0
    for k in range(steps):
        assert sim.step(torque, False).in_contact[0], f'left the ground at step {k}'
        phi[k + 1] = ph = sim.q[0, 2]
        if k % 50 == 0:
            # v_CoM + w x sigma = 0 at the start-of-step configuration (the one solved)
            xd, yd, w, _ = sim.u[0]
            sx, sy = shape.support(math.sin(ph - p.dt * w), math.cos(ph - p.dt * w))
            assert abs(xd - sy * w) < 1e-9 * (1 + abs(w))
            assert abs(yd + sx * w) < 1e-9 * (1 + abs(w))
    assert np.ptp(phi) > 0.3  # it really rolled
    t = np.arange(steps + 1) * p.dt
    ref = solve_ivp(
        eq15(p, shape, torque), (0, t[-1]), [phi0, w0], t_eval=t, rtol=1e-10, atol=1e-12
    )
    return np.sqrt(np.mean((phi - ref.y[0]) ** 2))


def test_flat_ellipse_converges_to_the_rolling_ode_at_first_order():
    # A/B = 2: the contact point races along the flat side, the O(dt) error of the
    # semi-implicit step is larger (0.026 rad at dt = 2e-4 s), and shrinks with dt
    coarse = rolling_error(RobotParams(shape=ELLIPSES[2], friction=10.0))
    fine = rolling_error(RobotParams(shape=ELLIPSES[2], friction=10.0, dt=5e-5))
    assert fine < 0.3 * coarse
    assert fine < 0.01


@pytest.mark.parametrize('spec', ELLIPSES[:2])
@pytest.mark.parametrize('backend', BACKENDS)
def test_rolling_ellipse_follows_the_rolling_ode_with_a_still_contact_point(spec, backend):
    assert rolling_error(RobotParams(shape=spec, friction=10.0), backend=backend) < 1e-3


def rocking_loss(spec, dt, backend):
    """Relative energy lost over 1 s of rocking without slip with T = 0, no brake; asserts
    that no 10-step stretch gains energy."""
    p = RobotParams(shape=spec, friction=10.0, dt=dt)
    sim = Simulator(p, n=2, backend=backend)
    starts = [rolling_state(p, 0.5, 0.0), rolling_state(p, -0.2, 2.5)]
    sim.set_state(np.array([s[0] for s in starts]), np.array([s[1] for s in starts]))
    E0 = sim.energy()
    prev = E0
    for _ in range(round(1.0 / dt) // 10):
        sim.run(10, 0.0, False)
        E = sim.energy()
        assert np.all(prev + 1e-12 * (1 + prev) >= E)
        prev = E
    assert sim.solver_fallbacks == 0
    return (E0 - prev) / E0


@pytest.mark.parametrize('spec', ELLIPSES)
@pytest.mark.parametrize('backend', BACKENDS)
def test_rocking_ellipse_with_t0_keeps_its_energy_up_to_the_first_order_step(spec, backend):
    # the rolling ODE conserves E (test above); the semi-implicit stepper only loses energy,
    # O(dt): 1.4 % in 2 s for the disc at dt = 2e-4 s, 4.6 % for A/B = 1.33, 22 % for A/B = 2;
    # a quarter of the step loses about a quarter of it
    coarse = rocking_loss(spec, 2e-4, backend)
    fine = rocking_loss(spec, 5e-5, 'numba')
    assert np.all(coarse > 0.0)
    assert np.all(fine < 0.3 * coarse)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    shape=ellipses(),
    phi=st.floats(-math.pi, math.pi),
    gap=st.floats(-1e-3, 1e-3),
    vel=st.tuples(*[st.floats(-5.0, 5.0)] * 3),
    thd=st.floats(-100.0, 100.0),
    brake=st.booleans(),
)
def test_no_ellipse_step_creates_energy(shape, phi, gap, vel, thd, brake):
    p = RobotParams(shape=shape.spec(), eccentricity=shape.eccentricity)
    for backend in BACKENDS:
        sim = Simulator(p, shape=shape, backend=backend)
        y = -shape.support(math.sin(phi), math.cos(phi))[1] + gap
        sim.set_state([0.0, y, phi, 0.0], [vel[0], vel[1], vel[2], thd])
        E0 = sim.energy()[0]
        scale = E0 + 0.5 * p.mass * (vel[0] ** 2 + vel[1] ** 2) + 1.0
        info = sim.step(0.0, brake)
        assert sim.energy()[0] <= E0 + 1e-12 * scale
        assert (
            abs(info.tangential_impulse[0])
            <= p.friction * info.normal_impulse[0] * (1 + 1e-12) + 1e-15
        )


def random_run(p, shape, backend, seed=3, n=3, steps=3000):
    sim = Simulator(p, n, shape=shape, backend=backend)
    rng = np.random.default_rng(seed)
    q = np.zeros((n, 4))
    q[:, 2] = rng.uniform(-1, 1, n)
    q[:, 1] = [-shape.support(math.sin(f), math.cos(f))[1] + 0.02 for f in q[:, 2]]
    sim.set_state(q, rng.normal(0, 1, (n, 4)) * [0.5, 0.5, 3, 30])
    for _ in range(steps):
        sim.step(rng.uniform(0.0, 0.3, n), rng.random(n) < 0.01)
    return sim


@pytest.mark.parametrize('brake_model', ['ideal', 'servo'])
@pytest.mark.parametrize('backend', BACKENDS)
def test_ellipse_with_equal_axes_is_the_disc(brake_model, backend):
    p = RobotParams(brake_model=brake_model)
    disc = random_run(p, OffCentredDisc(p.radius, p.eccentricity), backend)
    ell = random_run(p, Ellipse(p.radius, p.radius, p.eccentricity), backend)
    np.testing.assert_allclose(ell.q, disc.q, rtol=0, atol=1e-11)
    np.testing.assert_allclose(ell.u, disc.u, rtol=0, atol=1e-9)
    assert type(RobotParams(shape='ellipse:0.2:0.2').foot()) is Ellipse


@pytest.mark.parametrize('spec', ELLIPSES)
@pytest.mark.parametrize('brake_model', ['ideal', 'servo'])
def test_compiled_ellipse_equals_numpy(spec, brake_model):
    p = RobotParams(shape=spec, brake_model=brake_model)
    ref = random_run(p, p.foot(), 'numpy')
    fast = random_run(p, p.foot(), 'numba')
    assert fast.backend == 'numba'
    np.testing.assert_allclose(fast.q, ref.q, rtol=0, atol=1e-12)
    np.testing.assert_allclose(fast.u, ref.u, rtol=0, atol=1e-10)
    held = Simulator(p, 2, backend='numba')
    step = Simulator(p, 2, backend='numpy')
    held.run(2000, 0.2, False)
    for _ in range(2000):
        step.step(0.2, False)
    np.testing.assert_allclose(held.q, step.q, rtol=0, atol=1e-12)


def test_rest_height_and_specs():
    assert RobotParams(shape='ellipse:0.25:0.18').rest_height == pytest.approx(0.08)
    assert check_shape_spec(' disc ')[0] == 'disc'
    assert parse_shape('ellipse:0.25:0.18', 0.2, 0.1).spec() == 'ellipse:0.25:0.18'
    for bad in ('ellipse', 'ellipse:0.2', 'ellipse:a:b', 'ellipse:-1:0.2', 'square', 3):
        with pytest.raises(ValueError, match='ellipse:A:B'):
            check_shape_spec(bad)
    with pytest.raises(ValueError, match='unstable'):
        RobotParams(shape='ellipse:0.1:0.3')
    with pytest.raises(ValueError, match='B > eccentricity'):
        RobotParams(shape='ellipse:0.3:0.05')
