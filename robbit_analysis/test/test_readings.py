"""The two readings the paper leaves open, in the ROS-free tools: torque side and mass model.

`torque_reference: motor` means the commanded T is the motor's and the flywheel gets
gear_ratio * T (robbit_control.motor converts it so in the stack). So a motor-side run with T
must be the flywheel-side run with 2.4 T, in the sweep, the return map (both backends) and
the fixed-point search (T* divided by 2.4). `mass_model: body` takes the flywheel's mass out
of the translational mass, which changes the map and the gait.
"""

from dataclasses import fields

import numpy as np
import pytest

physics = pytest.importorskip('robbit_sim.physics')

from robbit_analysis import fixed_points_cli, sweep  # noqa: E402
from robbit_analysis.theory.fixed_points import solve_fixed_points, takeoff_state  # noqa: E402
from robbit_analysis.theory.return_map import MapParams, return_map  # noqa: E402

GEAR = physics.RobotParams().gear_ratio
TORQUE = np.array([0.07, 0.1, 0.125])
LIMIT = np.array([0.059, 0.05, 0.065])
STATES = np.array([[-0.5, 0.3], [-1.1, 0.8], [-0.6, 0.9]])  # take-off angle, energy


@pytest.mark.parametrize('backend', ['numba', 'numpy'])
def test_motor_sweep_equals_a_flywheel_sweep_with_the_geared_torque(backend):
    motor = sweep.simulate_chunk(TORQUE, LIMIT, 2.0, 1.0, backend=backend)  # the default
    flywheel = sweep.simulate_chunk(
        GEAR * TORQUE, LIMIT, 2.0, 1.0, backend=backend, torque_reference='flywheel'
    )
    for m, f, t in zip(motor, flywheel, TORQUE, strict=True):
        assert m['torque'] == t  # reported on the commanded side
        assert {k: v for k, v in m.items() if k != 'torque'} == {
            k: v for k, v in f.items() if k != 'torque'
        }
    assert sum(r['hop_frequency'] for r in motor) > 0.0
    with pytest.raises(ValueError, match='torque_reference'):
        sweep.simulate_chunk(TORQUE, LIMIT, 0.1, 0.1, torque_reference='gear')


def test_body_mass_model_changes_the_sweep():
    total = sweep.simulate_chunk(TORQUE, LIMIT, 2.0, 1.0)
    body = sweep.simulate_chunk(TORQUE, LIMIT, 2.0, 1.0, robot={'mass_model': 'body'})
    assert [r['speed'] for r in total] != [r['speed'] for r in body]


def test_map_params_follow_the_robot():
    robot = physics.RobotParams(mass_model='body')
    p = MapParams.from_robot(robot, torque_reference='motor')
    assert p.mass == robot.body_mass
    assert MapParams.from_robot(physics.RobotParams()).mass == pytest.approx(0.974 + 0.431)
    assert (p.gear_ratio, p.torque_scale) == (GEAR, GEAR)
    assert MapParams().torque_scale == GEAR  # motor, the default (docs/fidelity.md)
    assert MapParams(torque_reference='flywheel').torque_scale == 1.0
    with pytest.raises(ValueError, match='torque_reference'):
        MapParams(torque_reference='output')


@pytest.mark.parametrize('backend', ['numba', 'numpy'])
def test_motor_return_map_equals_the_flywheel_map_with_the_geared_torque(backend):
    flywheel = MapParams.default(torque_reference='flywheel')
    motor = MapParams.default()
    phi0 = STATES[:, 0]
    w0 = takeoff_state(phi0, STATES[:, 1], flywheel)
    got = return_map(phi0, w0, TORQUE, LIMIT, motor, backend=backend)
    ref = return_map(phi0, w0, GEAR * TORQUE, LIMIT, flywheel, backend=backend)
    assert ref.ok.any()
    for f in fields(ref):
        np.testing.assert_array_equal(getattr(got, f.name), getattr(ref, f.name), f.name)


@pytest.mark.parametrize('backend', ['numba', 'numpy'])
def test_motor_fixed_points_are_the_flywheel_ones_divided_by_the_gear(backend):
    flywheel = MapParams.default(torque_reference='flywheel')
    motor = MapParams.default()
    body = MapParams.from_robot(
        physics.RobotParams(mass_model='body'), torque_reference='flywheel'
    )
    phi0 = STATES[:, 0]
    w0 = takeoff_state(phi0, STATES[:, 1], flywheel)
    ref = solve_fixed_points(phi0, w0, flywheel, backend=backend)
    got = solve_fixed_points(phi0, w0, motor, backend=backend)
    assert ref.converged.all() and got.converged.all()
    np.testing.assert_allclose(got.torque * GEAR, ref.torque, rtol=1e-9)
    np.testing.assert_allclose(got.impulse_limit, ref.impulse_limit, rtol=1e-9)
    # the lighter translational mass needs another control for the same take-off state
    w_body = takeoff_state(phi0, STATES[:, 1], body)
    light = solve_fixed_points(phi0, w_body, body, backend=backend)
    assert light.converged.all()
    assert not np.allclose(light.torque, ref.torque, rtol=1e-3)


def test_clis_take_the_readings(tmp_path, capsys):
    args = ['--angle', '-0.5', '--energy', '0.3', '--no-plot', '--no-progress']
    for reference in ('flywheel', 'motor'):
        out = tmp_path / f'fp-{reference}'
        cli = [*args, '--out', str(out), '--torque-reference', reference]
        assert fixed_points_cli.main(cli) == 0
    rows = {
        ref: fixed_points_cli.read_csv(tmp_path / f'fp-{ref}' / 'fixed_points.csv')
        for ref in ('flywheel', 'motor')
    }
    assert float(rows['motor'].torque[0, 0]) * GEAR == pytest.approx(
        float(rows['flywheel'].torque[0, 0]), rel=1e-9
    )
    out = tmp_path / 'sweep'
    sweep.main(
        [
            '--torque',
            '0.1',
            '--impulse-limit',
            '0.059',
            '--duration',
            '2',
            '--window',
            '1',
            '--torque-reference',
            'motor',  # the default, given to show it
            '--mass-model',
            'body',
            '--no-plot',
            '--no-progress',
            '--out',
            str(out),
        ]
    )
    text = (out / 'sweep.csv').read_text()
    ref = sweep.simulate_chunk(
        np.array([GEAR * 0.1]),
        np.array([0.059]),
        2.0,
        1.0,
        robot={'mass_model': 'body'},
        torque_reference='flywheel',
    )[0]
    assert repr(ref['speed']) in text
    capsys.readouterr()
