"""robbit.yaml against the one source of the robot's constants (ROS-free).

The drivers' sections do not restate a robot constant (their defaults are robbit_common.robot);
sim_node's physics/epos2/servo block is kept for the bag's record of the run, and must equal
the sim's declared defaults, which are robbit_common.robot's.
"""

import pathlib

import pytest
import yaml

from robbit_common import robot
from robbit_sim.sim_params import SIM_SPECS, defaults

CONFIG = pathlib.Path(__file__).resolve().parents[1] / 'config' / 'robbit.yaml'
# Parameters of the drivers whose default is a robot constant.
ROBOT_CONSTANTS = {
    'motor_driver': ('gear_ratio', 'torque_constant', 'counts_per_revolution'),
    'brake_trigger': (
        'inertia_body',
        'inertia_flywheel',
        'gear_ratio',
        'servo_frame_period',
        'servo_engage_us',
        'servo_release_us',
    ),
}


def _parameters(node: str) -> dict:
    return yaml.safe_load(CONFIG.read_text())[f'/robbit/{node}']['ros__parameters']


@pytest.mark.parametrize('node', sorted(ROBOT_CONSTANTS))
def test_driver_sections_do_not_restate_robot_constants(node):
    restated = set(ROBOT_CONSTANTS[node]) & set(_parameters(node))
    assert not restated, f'{node}: {sorted(restated)} come from robbit_common.robot'


def test_sim_robot_block_equals_the_sim_defaults():
    sim = _parameters('sim_node')
    want = defaults(SIM_SPECS)
    for group in ('physics', 'epos2', 'servo'):
        for name, value in sim[group].items():
            assert value == want[f'{group}.{name}'], f'sim_node {group}.{name}'


def test_sim_defaults_are_the_robot_constants():
    want = defaults(SIM_SPECS)
    assert want['physics.body_inertia'] == robot.BODY_INERTIA
    assert want['physics.flywheel_inertia'] == robot.FLYWHEEL_INERTIA
    assert want['physics.gear_ratio'] == robot.GEAR_RATIO
    assert want['epos2.torque_constant'] == robot.TORQUE_CONSTANT
    assert want['epos2.counts_per_revolution'] == robot.COUNTS_PER_REVOLUTION
    assert want['servo.engage_pulse_us'] == robot.SERVO_ENGAGE_PULSE_US
    assert want['servo.release_pulse_us'] == robot.SERVO_RELEASE_PULSE_US
    assert want['servo.frame_period'] == robot.SERVO_FRAME_PERIOD


def test_effective_parameters_apply_per_run_values_and_overrides():
    """What the recorder stores as the run's parameters: the file, then the stack's per-run
    values, then -p overrides (dotted names nested, strings parsed as YAML), file untouched."""
    from robbit_bringup.graph import NodeSpec, effective_parameters

    config = yaml.safe_load(CONFIG.read_text())
    before = yaml.safe_dump(config)
    sim = NodeSpec('sim_node', 'robbit_sim', 'sim_node', parameters=(('pacing', 'lockstep'),))
    mocap = NodeSpec('mocap_node', 'robbit_sim', 'mocap_node')
    overrides = {'sim_node': [('physics.body_inertia', '0.0034')], 'mocap_node': [('seed', 7)]}
    out = effective_parameters(config, (sim, mocap), overrides)
    sim_p = out['/robbit/sim_node']['ros__parameters']
    assert sim_p['pacing'] == 'lockstep'
    assert sim_p['physics']['body_inertia'] == 0.0034  # parsed, in its nested block
    assert (
        sim_p['physics']['eccentricity']
        == config['/robbit/sim_node']['ros__parameters']['physics']['eccentricity']
    )
    assert out['/robbit/mocap_node']['ros__parameters']['seed'] == 7
    assert yaml.safe_dump(config) == before
