"""The parameter tables of the drivers' links against what each link declares (real rcl)."""

from __future__ import annotations

import pytest

from robbit_control.links import SERVO_LINK_PARAMETERS
from robbit_control.transports import MOTOR_TRANSPORT_PARAMETERS


def declare_torque(node):
    return node.declare_parameter('torque', 0.16).value


def test_known_but_unused_parameters_pass(make_node):
    node = make_node('-p', 'servo_port:=/dev/ttyACM1', '-p', 'torque:=0.1')
    declare_torque(node)
    node.accept_unused_parameters(SERVO_LINK_PARAMETERS['serial'])
    node.check_overrides()


@pytest.mark.parametrize('kind', ['epos2', 'serial'])
def test_transport_parameter_tables_match_their_declarations(make_node, kind):
    """The names motor_driver/brake_trigger pass unused are exactly what a transport declares."""
    node = make_node()
    before = set(node._parameters)
    if kind == 'epos2':
        from robbit_control.epos2_transport import declare_parameters

        table = MOTOR_TRANSPORT_PARAMETERS
    else:
        from robbit_control.serial_servo_link import declare_parameters

        table = SERVO_LINK_PARAMETERS
    declare_parameters(node)
    assert set(node._parameters) - before == set(table[kind])
