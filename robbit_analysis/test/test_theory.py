"""Tests of the return map, fixed points, stability and cube formulas (robbit_analysis.theory).

Closed forms and invariants first (flight gap, impact momentum, stance energy integral, eq 21
by hand), then the fixed-point properties the issue asks for, then the map against the
sim's time-stepper.
"""

import math

import numpy as np
import pytest
from theory_cases import STATES, P

from robbit_analysis.theory import cube
from robbit_analysis.theory.fixed_points import (
    FixedPointGrid,
    fixed_point_grid,
    solve_fixed_point_scipy,
    solve_fixed_points,
    takeoff_state,
)
from robbit_analysis.theory.return_map import (
    contact_inertia,
    posture_energy,
    return_map,
    rolling_velocity,
    takeoff_energy,
)
from robbit_analysis.theory.stability import fixed_point_stability


@pytest.fixture(scope='module')
def solved():
    phi0 = STATES[:, 0]
    w0 = takeoff_state(phi0, STATES[:, 1], P)
    sol = solve_fixed_points(phi0, w0, P)
    assert sol.converged.all()
    return phi0, w0, sol


def test_takeoff_energy_definition():
    phi, e = -0.7, 0.6
    w = float(takeoff_state(phi, e, P))
    assert w < 0.0
    m, a, r, i_s, g = P.mass, P.eccentricity, P.radius, P.body_inertia, P.gravity
    j_c = m * r**2 + m * a**2 + i_s - 2 * m * r * a * math.cos(phi)
    assert 0.5 * j_c * w**2 + m * g * a * (1 - math.cos(phi)) == pytest.approx(e, rel=1e-12)
    assert np.isnan(takeoff_state(-1.0, 0.5 * float(posture_energy(-1.0, P)), P))


@pytest.mark.parametrize('backend', ['numpy', 'numba'])
def test_touchdown_is_a_root_to_round_off(backend):
    """The flight ends on the ground to the last bits: a Newton step that no longer moves the
    time is the root, even on the bracket's edge (it used to bisect away from it: 1e-13 m)."""
    rng = np.random.default_rng(3)
    phi0, w0 = rng.uniform(-1.0, -0.3, 500), rng.uniform(-4.0, -2.0, 500)
    res = return_map(phi0, w0, 0.25, 0.055, P, backend=backend)
    _vx0, vy0 = rolling_velocity(phi0, w0, P)
    t = res.flight_time
    y = P.radius - P.eccentricity * np.cos(phi0) + vy0 * t - 0.5 * P.gravity * t**2
    gap = y + P.eccentricity * np.cos(res.touchdown_phi) - P.radius
    assert np.isfinite(gap).all()
    assert np.abs(gap).max() <= 1e-15


def test_cycle_invariants():
    """Touchdown on the ground, momentum about the contact kept, eq 15's energy integral."""
    phi0, w0, torque, dz = -0.5, -3.3, 0.28, 0.052
    res = return_map(phi0, w0, torque, dz, P)
    assert res.flags[0] == 0
    t_f, phi_td = res.flight_time[0], res.touchdown_phi[0]
    vx0, vy0 = rolling_velocity(phi0, w0, P)
    y_td = P.radius - P.eccentricity * math.cos(phi0) + vy0 * t_f - 0.5 * P.gravity * t_f**2
    assert y_td + P.eccentricity * math.cos(phi_td) - P.radius == pytest.approx(0, abs=1e-12)
    # Flight in closed form (the hold-off outlasts this flight: no torque in the air).
    assert t_f < P.hold_time
    w_up = w0 + dz / P.body_inertia
    assert phi_td == pytest.approx(phi0 + w_up * t_f, abs=1e-12)
    # Impact: angular momentum about the contact point is conserved (eq 5 with eps = 0).
    s, c = math.sin(phi_td), math.cos(phi_td)
    vy_td = vy0 - P.gravity * t_f
    before = P.body_inertia * w_up + P.mass * (
        P.eccentricity * s * vy_td - (P.radius - P.eccentricity * c) * vx0
    )
    assert contact_inertia(phi_td, P) * res.touchdown_phi_dot_plus[0] == pytest.approx(
        before, rel=1e-12
    )
    # Stance (after the hold-off) conserves H = E + T phi: check across the whole stance,
    # with the torque-off part of it computed separately from a map with no hold-off.
    no_hold = P.replace(hold_time=0.0)
    res0 = return_map(phi0, w0, torque, dz, no_hold)
    h_td = (
        takeoff_energy(res0.touchdown_phi, res0.touchdown_phi_dot_plus, P)
        + torque * res0.touchdown_phi
    )
    h_to = takeoff_energy(res0.phi, res0.phi_dot, P) + torque * res0.phi
    assert h_to[0] == pytest.approx(h_td[0], rel=1e-9)
    # The stance ends exactly at the impulse limit. With no hold-off the torque is on from
    # the brake (not gated by contact), so the flywheel gained T * period / I_R.
    flywheel = w_up + torque * res0.period[0] / P.flywheel_inertia
    assert P.impulse_gain * (flywheel - res0.phi_dot[0]) == pytest.approx(dz, rel=1e-11)


def test_fixed_point_maps_to_itself(solved):
    phi0, w0, sol = solved
    res = return_map(phi0, w0, sol.torque, sol.impulse_limit, P)
    assert (res.flags == 0).all()
    assert np.max(np.abs(res.phi - phi0)) < 1e-9
    assert np.max(np.abs(res.phi_dot - w0)) < 1e-9
    # Inside (or near) Table I's control ranges.
    assert ((sol.torque > 0.1) & (sol.torque < 0.45)).all()
    assert ((sol.impulse_limit > 0.04) & (sol.impulse_limit < 0.08)).all()


def test_scipy_root_finds_the_same_control(solved):
    phi0, w0, sol = solved
    t, d, ok = solve_fixed_point_scipy(
        phi0[0], w0[0], P, (sol.torque[0] * 1.03, sol.impulse_limit[0] * 0.98)
    )
    assert ok
    assert t == pytest.approx(sol.torque[0], rel=1e-7)
    assert d == pytest.approx(sol.impulse_limit[0], rel=1e-7)


def test_eigenvalues_do_not_depend_on_the_step(solved):
    phi0, w0, sol = solved
    lams = [
        fixed_point_stability(phi0, w0, sol.torque, sol.impulse_limit, P, steps=(h,)).eigenvalues
        for h in (1e-4, 1e-5, 1e-6)
    ]
    for other in lams[1:]:
        assert np.max(np.abs(other - lams[0])) < 1e-4
    st = fixed_point_stability(phi0, w0, sol.torque, sol.impulse_limit, P)
    assert np.all(st.step_change < 1e-5)
    # A perturbation decays at the rate of the dominant eigenvalue (stable points).
    assert np.all(st.eig_max_abs[:2] < 1.0)


def test_dominant_eigenvalue_matches_iteration(solved):
    phi0, w0, sol = solved
    st = fixed_point_stability(phi0[:1], w0[:1], sol.torque[:1], sol.impulse_limit[:1], P)
    lam = st.eigenvalues[0]
    vec = np.linalg.eig(st.jacobian[0])[1]
    v = np.real(vec[:, np.argmax(np.abs(np.linalg.eigvals(st.jacobian[0])))])
    d = 1e-6 * v
    res = return_map(phi0[0] + d[0], w0[0] + d[1], sol.torque[0], sol.impulse_limit[0], P)
    out = np.array([res.phi[0] - phi0[0], res.phi_dot[0] - w0[0]])
    assert out == pytest.approx(np.real(lam[0]) * d, abs=1e-9)


def test_small_grid_statuses():
    grid = fixed_point_grid(np.array([-1.0, -0.5]), np.array([0.05, 0.3, 0.8]), P, classify=False)
    assert grid.status[0, 0] == 'energy_below_posture'
    assert np.isnan(grid.torque[0, 0])
    assert grid.status[1, 1] == 'stable'
    ok = np.isfinite(grid.torque)
    assert np.nanmax(grid.residual[ok]) < 1e-9
    assert set(grid.rows()[0]) == set(FixedPointGrid.COLUMNS)


def test_cube_against_hand_computation():
    # l = 2 (R - a) = 0.2 m, m = 0.974 + 0.431 = 1.405 kg, I_S = 3e-3 kg m^2, g = 9.81.
    lever = cube.cube_lever(0.2, 0.1)
    assert lever == pytest.approx(0.2)
    pivot = 1.405 * 0.2**2 + 3e-3  # 0.0592 kg m^2
    # eq 21 at u = 0.5 m/s, alpha = 45 deg: 9.81 * 0.0592 / (2 * 0.2 * 0.5 * 0.70711)
    hand = 0.580752 / 0.1414214  # 4.10652 N m s / m
    got = cube.cube_impulse_per_distance(0.5, lever=lever, mass=1.405, inertia=3e-3)
    assert got == pytest.approx(hand, rel=1e-5)
    assert cube.cube_impulse_per_distance(
        0.5, lever=lever, mass=1.405, inertia=3e-3, restitution=0.87
    ) == pytest.approx(0.13 * hand, rel=1e-5)
    assert cube.cube_speed(got, lever=lever, mass=1.405, inertia=3e-3) == pytest.approx(0.5)
    # Take-off energy: lift the CoM from l sin 45 deg to l: 1.405 * 9.81 * 0.2 * 0.29289
    energy = cube.cube_takeoff_energy(lever=lever, mass=1.405)
    assert energy == pytest.approx(0.80737, rel=1e-4)  # the paper's "~0.8 J"
    impulse = cube.cube_takeoff_impulse(lever=lever, mass=1.405, inertia=3e-3)
    assert impulse == pytest.approx(math.sqrt(2 * 0.80737 * pivot), rel=1e-4)  # ~0.309
    assert cube.cube_line_for(P, 0.5) == pytest.approx(hand, rel=1e-5)


def test_map_agrees_with_the_time_stepper():
    """A stable fixed-point control run from rest in robbit_sim converges to the map's gait.

    Measured (dt = 2e-4 s): period within 0.05 %, speed 2.0 % below the map. One cycle
    started on the fixed point differs by ~0.25 % in distance (semi-implicit Euler, O(dt)),
    and the sim's own fixed point moves by that error times |(I - A)^-1|, which is large
    because the slow eigenvalue is close to 1; 4 % (speed) and 0.5 % (period) bound it.
    """
    physics = pytest.importorskip('robbit_sim.physics')
    msi = pytest.importorskip('robbit_control.msi')
    phi0 = np.array([-0.5])
    w0 = takeoff_state(phi0, np.array([0.3]), P)
    sol = solve_fixed_points(phi0, w0, P)
    res = return_map(phi0, w0, sol.torque, sol.impulse_limit, P)
    map_speed, map_period = res.distance[0] / res.period[0], res.period[0]

    robot = physics.RobotParams()
    sim = physics.Simulator(robot, 1)
    cycle = msi.MsiCycle(
        msi.MsiParams(
            torque=sol.torque, impulse_limit=sol.impulse_limit, impulse_gain=robot.impulse_gain
        ),
        1,
    )
    brakes = []
    for _ in range(round(14.0 / robot.dt)):
        out = cycle.update(sim.t, sim.u[:, 3])
        if out.triggered[0]:
            brakes.append((sim.t, sim.q[0, 0]))
        sim.step(out.torque, out.brake)
    late = np.array([b for b in brakes if b[0] > 8.0])
    strides = np.diff(late[:, 0])
    sim_speed = (late[-1, 1] - late[0, 1]) / (late[-1, 0] - late[0, 0])
    assert np.std(strides) / np.mean(strides) < 0.01  # converged, period-1
    assert np.mean(strides) == pytest.approx(map_period, rel=0.005)
    assert sim_speed == pytest.approx(map_speed, rel=0.04)


def test_fixed_points_cli(tmp_path, capsys):
    from robbit_analysis import fixed_points_cli

    assert (
        fixed_points_cli.main(
            [
                '--angle',
                '-0.6:-0.5:2',
                '--energy',
                '0.05:0.3:2',
                '--out',
                str(tmp_path),
                '--processes',
                '1',
                '--no-progress',
            ]
        )
        == 0
    )
    grid = fixed_points_cli.read_csv(tmp_path / 'fixed_points.csv')
    assert grid.status.shape == (2, 2)
    assert grid.status[1, 1] == 'stable'
    header = (tmp_path / 'fixed_points.csv').read_text().splitlines()[0].split(',')
    assert header == list(FixedPointGrid.COLUMNS)
    for name in ('fp_torque.png', 'fp_impulse.png', 'fp_stability.png'):
        assert (tmp_path / name).stat().st_size > 1000
    with pytest.raises(SystemExit) as exc:
        fixed_points_cli.main(['--angle', '-0.6:-0.5', '--energy', '0.3', '--out', str(tmp_path)])
    assert exc.value.code == 2
    assert '--angle: expected A or A:B:N' in capsys.readouterr().err
