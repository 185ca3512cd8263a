"""robbit-call (ros2 service call's stand-in) against a real sim_node process over DDS."""

import subprocess

import pytest

from robbit_common.testing import NS_ARGS, resolve_executable

pytestmark = pytest.mark.ros


def call(*args, timeout=60):
    exe = str(resolve_executable('robbit_bringup', 'call'))
    return subprocess.run([exe, *args], capture_output=True, text=True, timeout=timeout)


def test_calls_with_and_without_type_values_and_bad_input(ros_processes):
    ros_processes('robbit_sim', 'sim_node', NS_ARGS, params={'rtf_log_period': 0.0})
    paused = call('/robbit/sim_node/pause')  # the type found in the graph
    assert paused.returncode == 0, paused.stderr
    assert 'success: True' in paused.stdout and "message: 'paused at sim time" in paused.stdout
    stepped = call(
        '/robbit/sim_node/step_simulation', 'robbit_msgs/srv/StepSimulation', '{steps: 25}'
    )
    assert stepped.returncode == 0, stepped.stderr
    assert 'success: True' in stepped.stdout and 'stepped 25 periods' in stepped.stdout
    bad = call('/robbit/sim_node/step_simulation', '{stepz: 1}')
    assert bad.returncode == 1 and 'has no field stepz' in bad.stderr
    assert 'Traceback' not in bad.stderr
    missing = call('/robbit/nobody/here', 'std_srvs/srv/Trigger', '--timeout', '1')
    assert missing.returncode == 1 and 'did not appear' in missing.stderr
    helped = call('--help')
    assert helped.returncode == 0 and 'ros2 service call' in helped.stdout
