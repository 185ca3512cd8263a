"""The compiled return map and fixed-point search against the numpy reference.

Same flags everywhere, floats to round-off: the compiled stance computes the RK4 stage sines
by angle addition (about an ulp from libm's), so a cycle differs from the reference by a few
1e-15, and a fixed point solved to a 1e-11 residual by at most that over the Jacobian.
"""

from dataclasses import fields

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
import numpy as np
import pytest
from theory_cases import STATES, P

from robbit_analysis.theory.fixed_points import (
    energy_torque,
    fixed_point_grid,
    solve_fixed_points,
    takeoff_state,
)
from robbit_analysis.theory.return_map import angle_section_map, return_map
from robbit_analysis.theory.stability import classify_unstable, fixed_point_stability


def assert_same_result(ref, got, rtol=1e-10, atol=1e-12):
    np.testing.assert_array_equal(got.flags, ref.flags)
    for f in fields(ref):
        if f.name == 'flags':
            continue
        np.testing.assert_allclose(
            getattr(got, f.name), getattr(ref, f.name), rtol=rtol, atol=atol, err_msg=f.name
        )


@pytest.fixture(scope='module')
def fixed_points():
    phi0 = STATES[:, 0]
    w0 = takeoff_state(phi0, STATES[:, 1], P)
    return phi0, w0, solve_fixed_points(phi0, w0, P, backend='numpy')


def test_return_map_equals_the_reference_on_the_theory_states(fixed_points):
    phi0, w0, sol = fixed_points
    # the fixed points, the cycle-invariants test's input, both torque gatings, no hold-off
    phis = np.concatenate([phi0, [-0.5]])
    ws = np.concatenate([w0, [-3.3]])
    torques = np.concatenate([sol.torque, [0.28]])
    limits = np.concatenate([sol.impulse_limit, [0.052]])
    for params in (P, P.replace(torque_gating='contact'), P.replace(hold_time=0.0)):
        ref = return_map(phis, ws, torques, limits, params, backend='numpy')
        got = return_map(phis, ws, torques, limits, params, backend='numba')
        assert_same_result(ref, got)
        ref_a, imp_ref = angle_section_map(phis, ws, torques, limits, params, backend='numpy')
        got_a, imp_got = angle_section_map(phis, ws, torques, limits, params, backend='numba')
        assert_same_result(ref_a, got_a)
        np.testing.assert_allclose(imp_got, imp_ref, rtol=1e-10, atol=1e-13)


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    cells=st.lists(
        st.tuples(
            st.floats(-1.6, 0.3),
            st.floats(-9.0, 1.0),
            st.floats(-0.05, 1.5),
            st.floats(-0.01, 0.25),
        ),
        min_size=1,
        max_size=20,
    ),
    gating=st.sampled_from(['hold', 'contact']),
    friction=st.floats(0.2, 3.0),
    hold_time=st.floats(0.0, 0.2),
    nan_at=st.integers(-1, 11),
)
def test_random_cycles_equal_the_reference(cells, gating, friction, hold_time, nan_at):
    """Random states and controls (invalid, failing and valid cycles), both event kinds."""
    params = P.replace(torque_gating=gating, friction=friction, hold_time=hold_time)
    phi0, w0, torque, dz = (np.array(v) for v in zip(*cells, strict=True))
    if 0 <= nan_at < phi0.size:
        w0[nan_at] = np.nan
    ref = return_map(phi0, w0, torque, dz, params, backend='numpy')
    got = return_map(phi0, w0, torque, dz, params, backend='numba')
    assert_same_result(ref, got, rtol=1e-9, atol=1e-11)
    ref_a, imp_ref = angle_section_map(phi0, w0, torque, dz, params, backend='numpy')
    got_a, imp_got = angle_section_map(phi0, w0, torque, dz, params, backend='numba')
    assert_same_result(ref_a, got_a, rtol=1e-9, atol=1e-11)
    np.testing.assert_allclose(imp_got, imp_ref, rtol=1e-9, atol=1e-12)
    # The lanes of map_cells (return_map) and the cell-by-cell `_cycle` (the fixed-point
    # search) give the same bits.
    from robbit_analysis.theory import compiled
    from robbit_analysis.theory.return_map import kernel_params

    for mode in (compiled.MODE_IMPULSE, compiled.MODE_ANGLE, compiled.MODE_HOLD):
        lanes = np.empty((compiled.N_OUT, phi0.size))
        cells = np.empty((compiled.N_OUT, phi0.size))
        args = (phi0, w0, torque, dz, kernel_params(params), mode)
        compiled.map_cells(*args, lanes)
        compiled.map_cells_scalar(*args, cells)
        np.testing.assert_array_equal(
            lanes[: compiled.O_W_HOLD + 1], cells[: compiled.O_W_HOLD + 1]
        )
    # One implementation for 1 and N: a cell alone gives what it gives in the batch.
    for backend, batch in (('numba', got), ('numpy', ref)):
        alone = return_map(phi0[-1], w0[-1], torque[-1], dz[-1], params, backend=backend)
        assert alone.flags[0] == batch.flags[-1]
        np.testing.assert_array_equal(alone.phi_dot[0], batch.phi_dot[-1])


def test_fixed_points_equal_the_reference(fixed_points):
    phi0, w0, ref = fixed_points
    got = solve_fixed_points(phi0, w0, P, backend='numba')
    assert got.converged.all() and ref.converged.all()
    np.testing.assert_array_equal(got.flags, ref.flags)
    np.testing.assert_array_equal(got.bracketed, ref.bracketed)
    np.testing.assert_allclose(got.torque, ref.torque, rtol=1e-9)
    np.testing.assert_allclose(got.impulse_limit, ref.impulse_limit, rtol=1e-9)
    assert np.all(got.residual < 1e-11)
    dz = ref.impulse_limit
    np.testing.assert_allclose(
        energy_torque(phi0, w0, dz, P, backend='numba'),
        energy_torque(phi0, w0, dz, P, backend='numpy'),
        rtol=1e-12,
    )
    st_ref = fixed_point_stability(phi0, w0, ref.torque, dz, P, backend='numpy')
    st_got = fixed_point_stability(phi0, w0, ref.torque, dz, P, backend='numba')
    np.testing.assert_allclose(st_got.eig_max_abs, st_ref.eig_max_abs, atol=1e-6)
    assert classify_unstable(phi0, w0, ref.torque, dz, P, n_iter=20, backend='numba') == (
        classify_unstable(phi0, w0, ref.torque, dz, P, n_iter=20, backend='numpy')
    )


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    angle=st.floats(-1.4, -0.1),
    energy=st.floats(0.05, 1.5),
    gating=st.sampled_from(['hold', 'contact']),
)
def test_random_fixed_points_equal_the_reference(angle, energy, gating):
    params = P.replace(torque_gating=gating)
    phi0 = np.array([angle])
    w0 = takeoff_state(phi0, np.array([energy]), params)
    ref = solve_fixed_points(phi0, w0, params, backend='numpy')
    got = solve_fixed_points(phi0, w0, params, backend='numba')
    np.testing.assert_array_equal(got.bracketed, ref.bracketed)
    if ref.converged[0] and got.converged[0]:
        np.testing.assert_array_equal(got.flags, ref.flags)
        np.testing.assert_allclose(got.torque, ref.torque, rtol=1e-8)
        np.testing.assert_allclose(got.impulse_limit, ref.impulse_limit, rtol=1e-8)
    else:
        # Newton stops at a 1e-11 residual: only a cell right at that edge may differ.
        assert min(ref.residual[0], got.residual[0]) < 1e-10 or (
            not ref.converged[0] and not got.converged[0]
        )


def test_grid_equals_the_reference():
    angles, energies = np.array([-1.0, -0.6, -0.2]), np.array([0.05, 0.3, 0.8, 1.3])
    ref = fixed_point_grid(angles, energies, P, backend='numpy')
    got = fixed_point_grid(angles, energies, P, backend='numba', processes=2, chunk_size=4)
    np.testing.assert_array_equal(got.status, ref.status)
    np.testing.assert_array_equal(got.orbit, ref.orbit)
    for name in ('torque', 'impulse_limit', 'speed', 'period', 'impulse_per_distance'):
        np.testing.assert_allclose(getattr(got, name), getattr(ref, name), rtol=1e-8)
    np.testing.assert_allclose(got.eig_max_abs, ref.eig_max_abs, atol=1e-6)


def test_bad_backend_is_refused():
    with pytest.raises(ValueError, match='backend'):
        return_map(-0.5, -3.0, 0.2, 0.05, P, backend='fortran')
