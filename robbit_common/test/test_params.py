"""Start-up rules of every Robbit node (robbit_common.params), in this process over real rcl.

Each test parses a real command line with rcl (``rclpy.init(args=...)`` on a context of its
own) and builds a :class:`RobbitNode` on it, the way a node's main() does; the node processes
themselves are tried in tests/test_faults_inputs.py.
"""

from __future__ import annotations

import pytest
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor
from rclpy.exceptions import InvalidParameterValueException
from rclpy.parameter import Parameter

from robbit_common import params
from robbit_common.params import StartupError


def declare_torque(node):
    descriptor = ParameterDescriptor(
        floating_point_range=[FloatingPointRange(from_value=0.0, to_value=5.0, step=0.0)]
    )
    return node.declare_parameter('torque', 0.16, descriptor).value


def test_integer_literal_for_a_double_is_accepted(make_node):
    node = make_node('-p', 'torque:=2', '-p', 'gains:=[1, 2]')
    assert declare_torque(node) == 2.0
    assert isinstance(node.get_parameter('torque').value, float)
    assert node.declare_parameter('gains', [0.5, 0.5]).value == [1.0, 2.0]


def test_integer_literal_out_of_range_meets_the_range_check(make_node):
    node = make_node('-p', 'torque:=-5')
    with pytest.raises(InvalidParameterValueException, match='out of range'):
        declare_torque(node)


def test_integer_set_at_run_time_for_a_double_is_accepted(make_node):
    node = make_node()
    declare_torque(node)
    (result,) = node.set_parameters([Parameter('torque', value=1)])
    assert result.successful, result.reason
    assert node.get_parameter('torque').value == 1.0
    (result,) = node.set_parameters([Parameter('torque', value=7)])
    assert not result.successful  # the range still holds
    (result,) = node.set_parameters([Parameter('torque', value='fast')])
    assert not result.successful  # and the type: a string is no number


def test_integer_parameter_stays_integer(make_node):
    node = make_node('-p', 'retries:=3')
    assert node.declare_parameter('retries', 2).value == 3


def test_unknown_parameter_names_the_node_and_the_parameter(make_node):
    node = make_node('-p', 'torqe:=0.2', '-p', 'nosuchparam:=1', name='brake_trigger')
    declare_torque(node)
    with pytest.raises(StartupError) as error:
        node.check_overrides()
    text = str(error.value)
    assert text.startswith('brake_trigger: unknown parameters ')
    assert "'nosuchparam'" in text and "'torqe' (did you mean 'torque'?)" in text


def test_unknown_parameter_from_a_params_file(make_node, tmp_path):
    path = tmp_path / 'p.yaml'
    path.write_text('/robbit/brake_trigger:\n  ros__parameters:\n    torque: 0\n    tourqe: 1\n')
    node = make_node('-r', '__ns:=/robbit', '--params-file', str(path), name='brake_trigger')
    assert declare_torque(node) == 0.0
    with pytest.raises(StartupError, match="unknown parameter 'tourqe'"):
        node.check_overrides()


@pytest.mark.parametrize(
    ('text', 'reason'),
    [
        ('', 'is empty: it holds no parameters'),
        ('just a string\n', "holds no parameters: it is a string ('just a string')"),
        ('- 1\n- 2\n', 'holds no parameters: it is a list'),
        ('42\n', 'holds no parameters: it is a number (42)'),
        ('a: [1,\n  b: }\n', 'not valid YAML at line 2, column 6'),
        ('node:\n  ros__parameters: 3\n', 'ros__parameters is a number'),
        ('node:\n  ros__parameters: {}\n', 'holds no parameters'),
        ('node: 3\n', "'node' is 3, neither a node"),
        ('\x00\x01\x02garbage\xff', 'parameter file'),
    ],
)
def test_params_file_without_parameters_is_refused(tmp_path, text, reason):
    path = tmp_path / 'bad.yaml'
    path.write_bytes(text.encode('latin-1'))
    with pytest.raises(StartupError) as error:
        params.check_params_file(path)
    message = str(error.value)
    assert str(path) in message and reason in message
    assert '\n' not in message


def test_params_file_missing_and_valid(tmp_path):
    with pytest.raises(StartupError, match='no such file'):
        params.check_params_file(tmp_path / 'missing.yaml')
    path = tmp_path / 'ok.yaml'
    path.write_text(
        '/**:\n  ros__parameters:\n    use_sim_time: true\n'
        'robbit:\n  sim_node:\n    ros__parameters:\n      physics:\n        dt: 0.001\n'
        '        radius: 0.1\n'
    )
    assert params.check_params_file(path) == 3


def test_init_checks_params_files_before_rcl(tmp_path):
    path = tmp_path / 'str.yaml'
    path.write_text('"a bare string"\n')
    with pytest.raises(StartupError, match='holds no parameters'):
        params.init('probe', ['x', '--ros-args', '--params-file', str(path)])
    assert params.params_files(['x', '--ros-args', '--params-file', 'a', '-p', 'b:=1']) == ['a']


def test_init_turns_an_rcl_refusal_into_one_line():
    with pytest.raises(StartupError) as error:
        params.init('probe', ['x', '--ros-args', '-r', 'a:=b:=c:=d', '--bogus-flag'])
    text = str(error.value)
    assert text.startswith('probe: ') and '\n' not in text and '.c:' not in text


def test_startup_failed_is_one_fatal_line_and_exit(capfd):
    error = InvalidParameterValueException('torque', -5.0, 'out of range 0..5')
    with pytest.raises(SystemExit) as exit_:
        params.startup_failed('brake_trigger', error, 3)
    assert exit_.value.code == 3
    lines = [line for line in capfd.readouterr().err.splitlines() if line.strip()]
    assert len(lines) == 1 and '[FATAL]' in lines[0]
    assert 'brake_trigger: parameter torque = -5.0 refused: out of range 0..5' in lines[0]
