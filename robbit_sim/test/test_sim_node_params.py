"""Parameter tables of sim_node/mocap_node against config/*.yaml and the validators (no ROS)."""

import pathlib

import pytest
import yaml

from robbit_sim.physics import RobotParams
from robbit_sim.sim_params import (
    MOCAP_SPECS,
    SIM_SPECS,
    check_sim_values,
    defaults,
)

CONFIG = pathlib.Path(__file__).resolve().parents[1] / 'config'


def flatten(tree, prefix=''):
    out = {}
    for key, value in tree.items():
        if isinstance(value, dict):
            out.update(flatten(value, f'{prefix}{key}.'))
        else:
            out[f'{prefix}{key}'] = value
    return out


@pytest.mark.parametrize(
    ('file', 'node', 'specs'),
    [('sim.yaml', 'sim_node', SIM_SPECS), ('mocap.yaml', 'mocap_node', MOCAP_SPECS)],
)
def test_yaml_lists_every_parameter_with_its_default(file, node, specs):
    tree = yaml.safe_load((CONFIG / file).read_text())
    values = flatten(tree[f'/**/{node}']['ros__parameters'])
    assert values == defaults(specs)
    for spec in specs:
        # the YAML type is the declared type (a 5 for a double would be refused by rclpy)
        assert type(values[spec.name]) is type(spec.default), spec.name


@pytest.mark.parametrize('spec', SIM_SPECS + MOCAP_SPECS, ids=lambda s: s.name)
def test_every_parameter_is_described_and_its_default_in_range(spec):
    assert spec.description
    if spec.low is not None:
        assert spec.low <= spec.default <= spec.high
    if spec.choices:
        assert spec.default in spec.choices


def test_physics_defaults_are_table_one():
    values = defaults(SIM_SPECS)
    for field in RobotParams.field_names():
        if field != 'servo_travel_time':
            assert values[f'physics.{field}'] == getattr(RobotParams(), field)
    assert check_sim_values(values) == ''


@pytest.mark.parametrize(
    ('change', 'reason'),
    [
        ({'physics.radius': 0.05}, 'radius > eccentricity'),
        ({'physics.shape': 'ellipse:0.2'}, "'ellipse:A:B'"),
        ({'physics.shape': 'ellipse:0.1:0.3'}, 'rest posture is unstable'),
        ({'physics.shape': 'ellipse:0.2:0.08'}, 'B > eccentricity'),
        ({'physics.dt': 3e-4}, 'whole number'),
        ({'state_publish_rate': 300.0}, 'divide'),
        ({'servo.engage_pulse_us': 1500.0}, 'differ'),
        ({'epos2.velocity_window': 1e-4}, 'velocity_window'),
        ({'pacing': 'warp'}, 'pacing'),
    ],
)
def test_inconsistent_sets_are_refused_with_the_reason(change, reason):
    assert reason in check_sim_values({**defaults(SIM_SPECS), **change})
