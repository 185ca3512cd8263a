"""The return map and fixed points of the ellipse foot: A = B is the disc, compiled = numpy,
and the ellipse's stance terms against closed forms (docs/model.md, docs/theory.md)."""

from dataclasses import fields

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
import numpy as np
import pytest

from robbit_analysis.theory.fixed_points import (
    solve_fixed_points,
    takeoff_state,
)
from robbit_analysis.theory.return_map import (
    MapParams,
    angle_section_map,
    contact_force,
    return_map,
    rolling_velocity,
    stance_acceleration,
    takeoff_energy,
)
from robbit_analysis.theory.stability import fixed_point_stability

DISC = MapParams.default()
ROUND = DISC.replace(shape=f'ellipse:{DISC.radius}:{DISC.radius}')
ELLIPSES = [DISC.replace(shape=s) for s in ('ellipse:0.24:0.18', 'ellipse:0.18:0.22')]
STATES = np.array([[-0.5, 0.3], [-1.1, 0.8], [-0.6, 0.9]])  # take-off angle, energy
ELLIPSE_STATES = np.array([[-0.4, 0.5], [-0.6, 0.9], [-0.8, 1.2]])


def assert_same(ref, got, rtol=1e-9, atol=1e-11):
    np.testing.assert_array_equal(got.flags, ref.flags)
    for f in fields(ref):
        if f.name != 'flags':
            np.testing.assert_allclose(
                getattr(got, f.name), getattr(ref, f.name), rtol=rtol, atol=atol, err_msg=f.name
            )


def cells(n=40, seed=5):
    rng = np.random.default_rng(seed)
    return (
        rng.uniform(-1.4, -0.1, n),
        rng.uniform(-8.0, -1.0, n),
        rng.uniform(0.05, 0.5, n),
        rng.uniform(0.02, 0.12, n),
    )


def test_round_ellipse_is_the_disc_in_the_map():
    assert ROUND.ellipse and not DISC.ellipse
    for backend in ('numpy', 'numba'):
        args = cells()
        assert_same(return_map(*args, DISC, backend=backend), return_map(*args, ROUND, backend))
        ref, imp_ref = angle_section_map(*args, DISC, backend=backend)
        got, imp_got = angle_section_map(*args, ROUND, backend=backend)
        assert_same(ref, got)
        np.testing.assert_allclose(imp_got, imp_ref, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize('backend', ['numpy', 'numba'])
def test_round_ellipse_has_the_disc_fixed_points(backend):
    phi0 = STATES[:, 0]
    w0 = takeoff_state(phi0, STATES[:, 1], DISC)
    np.testing.assert_allclose(takeoff_state(phi0, STATES[:, 1], ROUND), w0, rtol=1e-13)
    ref = solve_fixed_points(phi0, w0, DISC, backend=backend)
    got = solve_fixed_points(phi0, w0, ROUND, backend=backend)
    assert ref.converged.all() and got.converged.all()
    np.testing.assert_array_equal(got.flags, ref.flags)
    np.testing.assert_allclose(got.torque, ref.torque, rtol=1e-8)
    np.testing.assert_allclose(got.impulse_limit, ref.impulse_limit, rtol=1e-8)
    st_ref = fixed_point_stability(phi0, w0, ref.torque, ref.impulse_limit, DISC, backend=backend)
    st_got = fixed_point_stability(phi0, w0, ref.torque, ref.impulse_limit, ROUND, backend=backend)
    np.testing.assert_allclose(st_got.eig_max_abs, st_ref.eig_max_abs, atol=1e-6)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    which=st.sampled_from([0, 1]),
    seed=st.integers(0, 10_000),
    gating=st.sampled_from(['hold', 'contact']),
)
def test_compiled_ellipse_map_equals_numpy(which, seed, gating):
    params = ELLIPSES[which].replace(torque_gating=gating)
    args = cells(12, seed)
    assert_same(
        return_map(*args, params, backend='numpy'), return_map(*args, params, backend='numba')
    )
    ref, imp_ref = angle_section_map(*args, params, backend='numpy')
    got, imp_got = angle_section_map(*args, params, backend='numba')
    assert_same(ref, got)
    np.testing.assert_allclose(imp_got, imp_ref, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize('params', ELLIPSES, ids=lambda p: p.shape)
def test_ellipse_fixed_points_compiled_equal_numpy_and_close_the_cycle(params):
    phi0 = ELLIPSE_STATES[:, 0]
    w0 = takeoff_state(phi0, ELLIPSE_STATES[:, 1], params)
    np.testing.assert_allclose(takeoff_energy(phi0, w0, params), ELLIPSE_STATES[:, 1], rtol=1e-13)
    ref = solve_fixed_points(phi0, w0, params, backend='numpy')
    got = solve_fixed_points(phi0, w0, params, backend='numba')
    np.testing.assert_array_equal(got.converged, ref.converged)
    assert got.converged.any()
    ok = got.converged
    np.testing.assert_allclose(got.torque[ok], ref.torque[ok], rtol=1e-8)
    np.testing.assert_allclose(got.impulse_limit[ok], ref.impulse_limit[ok], rtol=1e-8)
    # a fixed point maps its take-off state onto itself
    res = return_map(phi0[ok], w0[ok], got.torque[ok], got.impulse_limit[ok], params)
    np.testing.assert_allclose(res.phi, phi0[ok], atol=1e-10)
    np.testing.assert_allclose(res.phi_dot, w0[ok], atol=1e-10)


@pytest.mark.parametrize('params', ELLIPSES, ids=lambda p: p.shape)
def test_ellipse_contact_force_is_m_times_the_rolling_com_acceleration(params):
    # d/dt of the rolling CoM velocity (sigma_y, -sigma_x) phi_dot along phi(t), by central
    # differences, against contact_force's closed form
    phi, w = np.array([-0.7, 0.1, 0.5]), np.array([-4.0, 2.0, -1.0])
    acc = stance_acceleration(phi, w, 0.2, params)
    h = 1e-5
    vp = np.array(rolling_velocity(phi + h * w + 0.5 * h * h * acc, w + h * acc, params))
    vm = np.array(rolling_velocity(phi - h * w + 0.5 * h * h * acc, w - h * acc, params))
    a_com = (vp - vm) / (2 * h)
    tangential, normal = contact_force(phi, w, acc, params)
    np.testing.assert_allclose(tangential, params.mass * a_com[0], rtol=1e-7, atol=1e-7)
    np.testing.assert_allclose(
        normal, params.mass * (a_com[1] + params.gravity), rtol=1e-7, atol=1e-7
    )


def test_bad_shape_is_refused():
    with pytest.raises(ValueError, match='unstable'):
        MapParams.default(shape='ellipse:0.1:0.3')
    with pytest.raises(ValueError, match='ellipse:A:B'):
        MapParams.default(shape='oval')


def test_shape_option_of_the_clis(tmp_path, capsys):
    """--shape ellipse:R:R gives the disc's fixed points and sweep rows (to round-off); an
    ellipse differs; bad and unstable shapes stop both tools with the reason."""
    import csv

    from robbit_analysis import fixed_points_cli, sweep

    def fixed_points(shape):
        out = tmp_path / f'fp-{shape}'
        argv = ['--angle', '-0.6:-0.5:2', '--energy', '0.3:0.5:2', '--out', str(out)]
        argv += ['--shape', shape, '--no-plot', '--no-progress', '--no-classify']
        assert fixed_points_cli.main(argv) == 0
        return fixed_points_cli.read_csv(out / 'fixed_points.csv')

    def sweep_rows(shape):
        out = tmp_path / f'sweep-{shape}'
        argv = ['--torque', '0.2:0.3:2', '--impulse-limit', '0.05', '--duration', '2']
        argv += ['--window', '1', '--shape', shape, '--out', str(out), '--no-plot']
        assert sweep.main([*argv, '--no-progress']) == 0
        with open(out / 'sweep.csv') as f:
            return list(csv.DictReader(f))

    disc, round_, wide = (
        fixed_points(s) for s in ('disc', 'ellipse:0.2:0.2', 'ellipse:0.24:0.18')
    )
    np.testing.assert_allclose(round_.torque, disc.torque, rtol=1e-8)
    np.testing.assert_array_equal(round_.status, disc.status)
    # tilting the wide ellipse off its flat bottom lifts the CoM more: the same take-off energy
    # leaves less (or no) kinetic energy at these angles
    assert (wide.status == 'energy_below_posture').sum() > (
        disc.status == 'energy_below_posture'
    ).sum()
    rows = {s: sweep_rows(s) for s in ('disc', 'ellipse:0.2:0.2', 'ellipse:0.24:0.18')}
    for a, b in zip(rows['disc'], rows['ellipse:0.2:0.2'], strict=True):
        assert float(a['speed']) == pytest.approx(float(b['speed']), rel=1e-6)
    assert float(rows['ellipse:0.24:0.18'][0]['speed']) != pytest.approx(
        float(rows['disc'][0]['speed']), rel=1e-3
    )
    for tool, argv in (
        (sweep.main, ['--torque', '0.2', '--impulse-limit', '0.05', '--duration', '1']),
        (fixed_points_cli.main, ['--angle', '-0.5', '--energy', '0.3']),
    ):
        for shape, reason in (('ellipse:0.2', "'ellipse:A:B'"), ('ellipse:0.1:0.3', 'unstable')):
            with pytest.raises(SystemExit) as exc:
                tool([*argv, '--shape', shape, '--out', str(tmp_path / 'never')])
            assert exc.value.code == 2
            assert reason in capsys.readouterr().err
