"""robbit-identify on real bags: recovery, the not-identifiable report, bad input refused.

The runs are the in-process closed loop (robbit_analysis.identify.closed_loop: the stack's own
controller classes and the sim's hardware, stepped in lockstep), written as MCAP bags laid out as
a stack run records them and read back by the identification like any other bag. Their sim
parameters are moved away from the defaults the fit starts from, as a robot's would be.
"""

import json
import math

import numpy as np
import pytest
import yaml

from robbit_analysis.identify import closed_loop
from robbit_analysis.identify.align import with_csv_poses
from robbit_analysis.identify.cli import main
from robbit_analysis.identify.fit import DEFAULT_FIT, identify
from robbit_analysis.identify.recording import read_recording
from robbit_sim.motive_csv import write_motive_csv
from robbit_sim.sim_params import SIM_SPECS, defaults

# A robot away from the defaults (the controller keeps assuming the defaults).
_D = defaults(SIM_SPECS)
MOVED = {
    'physics.body_inertia': _D['physics.body_inertia'] * 1.12,
    'physics.eccentricity': _D['physics.eccentricity'] * 0.92,
    'epos2.torque_constant': _D['epos2.torque_constant'] * 1.10,
    'physics.friction': _D['physics.friction'] * 0.8,
    'servo.speed_deg_per_s': _D['servo.speed_deg_per_s'] * 0.9,
}
FIT = 'physics.body_inertia,physics.eccentricity,epos2.torque_constant,servo_travel_time'
# The targets of issue 21 (errors against the truth).
BOUNDS = {
    'physics.body_inertia': 0.04,
    'physics.eccentricity': 0.02,
    'epos2.torque_constant': 0.02,
}


@pytest.fixture(scope='module')
def moved_run():
    return closed_loop.run(None, 6.0, sim=MOVED, mocap={'seed': 3})


@pytest.fixture(scope='module')
def moved_bag(moved_run, tmp_path_factory):
    return moved_run.write(tmp_path_factory.mktemp('bags') / 'moved.mcap')


def _refused(capsys, *argv):
    code = main([*map(str, argv), '--no-plots', '--no-progress'])
    err = capsys.readouterr().err
    assert code == 1, err
    assert err.startswith('robbit-identify: ')
    assert 'Traceback' not in err
    return err


def test_recovers_the_moved_robot_from_a_short_bag(moved_run, moved_bag, tmp_path, capsys):
    out = tmp_path / 'id'
    assert main([str(moved_bag), '--out', str(out), '--fit', FIT, '--no-progress']) == 0
    printed = capsys.readouterr().out
    report = json.loads((out / 'identification.json').read_text())
    truth = moved_run.truth
    params = report['parameters']
    assert report['hops_used'] >= 15
    assert report['bags'] and str(moved_bag) in json.dumps(report['bags'])
    for name, bound in BOUNDS.items():
        e = params[name]
        assert e['identifiable'] and not e['fixed'], name
        assert abs(e['estimate'] - truth[name]) <= bound * truth[name], (name, e, truth[name])
        low, high = e['ci95']
        assert low < e['estimate'] < high
        # the truth within twice the interval's half-width
        assert abs(e['estimate'] - truth[name]) <= (high - low), (name, e, truth[name])
    travel = closed_loop.travel_time(truth)
    fitted_travel = report['derived']['servo_travel_time']['estimate']
    assert abs(fitted_travel - travel) <= 0.005, (fitted_travel, travel)
    # the rest is reported as fixed at the configuration's value
    assert params['physics.flywheel_inertia']['fixed']
    assert params['physics.flywheel_inertia']['estimate'] == pytest.approx(
        truth['physics.flywheel_inertia']
    )
    # a runnable fitted robot, and the pictures
    config = yaml.safe_load((out / 'identified.yaml').read_text())
    sim = config['/robbit/sim_node']['ros__parameters']
    assert sim['physics']['body_inertia'] == pytest.approx(
        params['physics.body_inertia']['estimate']
    )
    assert sim['epos2']['torque_constant'] == pytest.approx(
        params['epos2.torque_constant']['estimate']
    )
    for png in ('hops.png', 'residuals.png', 'correlation.png'):
        assert (out / png).stat().st_size > 10_000, png
    assert 'physics.body_inertia' in printed and 'identified.yaml' in printed


def test_the_masses_are_reported_not_identifiable_with_their_combination(moved_bag):
    """Motion shows the masses only through the total and through ratios to the inertias and
    the torque: fitted with them, both masses are held (no interval) and the report names the
    combinations the data do fix; the others are still identified."""
    rec = read_recording(moved_bag)
    result = identify([rec], [*DEFAULT_FIT, 'physics.body_mass', 'physics.flywheel_mass'])
    masses = [result.parameters[n] for n in ('physics.body_mass', 'physics.flywheel_mass')]
    for e in masses:
        assert not e.identifiable and e.ci95 is None, e
        assert e.estimate == e.start, e  # held at the configuration, not a number from noise
        assert e.note.startswith('not identifiable'), e.note
    texts = [c['text'] for c in result.combinations]
    assert any('only the sum physics.body_mass + physics.flywheel_mass' in t for t in texts), texts
    assert any(t.startswith('scaling ') and 'physics.body_inertia' in t for t in texts), texts
    truth = rec.recorded_sim
    for name in ('physics.body_inertia', 'physics.eccentricity', 'epos2.torque_constant'):
        e = result.parameters[name]
        assert e.identifiable and e.ci95 is not None, e
        assert abs(e.estimate - truth[name]) <= BOUNDS[name] * truth[name], (name, e)
    result.model.close()


def test_a_bag_without_mocap_is_refused_naming_the_topic(moved_run, tmp_path, capsys):
    bag = moved_run.write(tmp_path / 'no_mocap.mcap', exclude=('mocap/pose',))
    err = _refused(capsys, bag, '--out', tmp_path / 'out')
    assert 'mocap/pose' in err and '--mocap-csv' in err
    assert not (tmp_path / 'out' / 'identification.json').exists()


def test_a_bag_without_a_brake_is_refused(moved_run, tmp_path, capsys):
    bag = moved_run.write(tmp_path / 'no_brake.mcap', exclude=('hw/servo/command', 'brake/events'))
    err = _refused(capsys, bag, '--out', tmp_path / 'out')
    assert 'no brake' in err and 'hw/servo/command' in err


def test_a_bag_of_one_hop_is_refused(tmp_path, capsys):
    run = closed_loop.run(None, 0.8)
    bag = run.write(tmp_path / 'one_hop.mcap')
    err = _refused(capsys, bag, '--out', tmp_path / 'out')
    assert 'hop' in err and 'record longer' in err


def test_a_csv_whose_clock_does_not_overlap_the_bag_is_refused(
    moved_run, moved_bag, tmp_path, capsys
):
    """The export of another run (another torque: other hop times) cannot be put on the bag's
    clock and is refused; the export of this run (Motive's clock from 0 at its take) can, and
    the offset found is where the take started on the bag's clock."""
    other = closed_loop.run(None, 6.0, control={'torque': 0.12}, mocap={'seed': 9})
    for name, run in (('other', other), ('own', moved_run)):
        pose = run.arrays['pose']
        write_motive_csv(
            tmp_path / f'{name}.csv',
            (pose[:, 0] - pose[0, 0]) * 1e-9,
            {'robbit': (pose[:, 2:5], pose[:, 5:9])},
            frame_rate=250.0,
        )
    err = _refused(
        capsys, moved_bag, '--out', tmp_path / 'out', '--mocap-csv', tmp_path / 'other.csv'
    )
    assert 'does not overlap' in err and 'other.csv' in err
    rec = read_recording(moved_bag)
    aligned = with_csv_poses(rec, tmp_path / 'own.csv', float(rec.sim['physics.dt']))
    first = moved_run.arrays['pose'][0, 0] * 1e-9
    offset = float(aligned.pose_source.split('offset ')[1].split(' s')[0])
    assert math.isclose(offset, first, abs_tol=0.003), (offset, first)
    assert len(aligned.pose_t) > 0.9 * len(rec.pose_t)
    assert np.all(np.diff(aligned.pose_t) > 0)
