"""Run-time parameter changes held to the start-up invariants, refused with the reason; what
cannot change at run time is read-only; every service of a running graph answers (issue 22).

Real node processes, real parameter services (rclpy's AsyncParameterClient, what `ros2 param
set` uses): setpoint_heartbeat 1.0 s on brake_trigger was accepted and 173 of 202 motor states
tripped; encoder_timeout 10 s was accepted (stale detection off); use_sim_time False was
accepted; sim_node took pacing max at SCHED_FIFO, the call timed out and the run overran.
"""

from __future__ import annotations

import re
import subprocess
import time

import pytest

from robbit_common.testing import NS_ARGS, resolve_executable

pytestmark = pytest.mark.ros

ANSWER_WITHIN = 5.0  # [s] the test's bound on a parameter service's answer (loaded host)


def client_for(test_node, node: str):
    from rclpy.parameter_client import AsyncParameterClient

    client = AsyncParameterClient(test_node.node, f'/robbit/{node}')
    assert client.wait_for_services(timeout_sec=60.0), f'no parameter services on {node}'
    return client


def set_one(test_node, client, name, value):
    """(successful, reason, seconds to the answer) of setting one parameter."""
    from rclpy.parameter import Parameter

    start = time.monotonic()
    future = client.set_parameters([Parameter(name, value=value)])
    test_node.spin_until(future.done, timeout=ANSWER_WITHIN, what=f'set {name}')
    result = future.result().results[0]
    return result.successful, result.reason, time.monotonic() - start


def test_brake_trigger_holds_its_invariants_at_run_time(ros_processes, test_node):
    ros_processes('robbit_control', 'brake_trigger', NS_ARGS, params={'use_sim_time': True})
    client = client_for(test_node, 'brake_trigger')
    ok, reason, _ = set_one(test_node, client, 'setpoint_heartbeat', 1.0)
    assert not ok and 'below encoder_timeout' in reason, reason
    ok, reason, _ = set_one(test_node, client, 'encoder_timeout', 10.0)
    assert not ok, reason  # at most 0.5 s: a longer one leaves a stance unwatched
    ok, reason, _ = set_one(test_node, client, 'use_sim_time', False)
    assert not ok and 'fixed at start' in reason, reason
    # a relation, not a constant: a longer timeout allows a longer heartbeat
    assert set_one(test_node, client, 'encoder_timeout', 0.2)[0]
    assert set_one(test_node, client, 'setpoint_heartbeat', 0.1)[0]
    ok, reason, _ = set_one(test_node, client, 'encoder_timeout', 0.05)
    assert not ok and 'setpoint_heartbeat' in reason, reason


def test_motor_driver_holds_its_invariants_at_run_time(ros_processes, test_node):
    ros_processes('robbit_control', 'motor_driver', NS_ARGS, params={'use_sim_time': True})
    client = client_for(test_node, 'motor_driver')
    ok, reason, _ = set_one(test_node, client, 'command_heartbeat', 0.05)
    assert not ok and 'below watchdog_timeout' in reason, reason
    ok, reason, _ = set_one(test_node, client, 'watchdog_timeout', 0.01)
    assert not ok and 'command_heartbeat' in reason, reason
    ok, reason, _ = set_one(test_node, client, 'use_sim_time', False)
    assert not ok and 'fixed at start' in reason, reason
    assert set_one(test_node, client, 'torque_limit', 0.3)[0]


def test_the_same_invariants_refuse_a_start(tmp_path):
    for executable, params in (
        ('brake_trigger', ['setpoint_heartbeat:=0.06']),
        ('motor_driver', ['command_heartbeat:=0.05']),
    ):
        cmd = [str(resolve_executable('robbit_control', executable)), *NS_ARGS]
        for item in params:
            cmd += ['-p', item]
        out = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
        assert out.returncode != 0
        assert re.search(r'must stay below', out.stdout + out.stderr), out.stdout + out.stderr
        assert 'Traceback' not in out.stdout + out.stderr


class OutsideNode:
    """A test node outside /robbit (the stack refuses a domain with /robbit nodes in it)."""

    def __init__(self):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node('probe', namespace='/outside', context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin_until(self, predicate, timeout: float, what: str):
        end = time.monotonic() + timeout
        while not predicate():
            assert time.monotonic() < end, f'timed out after {timeout} s waiting for {what}'
            self.executor.spin_once(timeout_sec=0.05)

    def close(self):
        import rclpy

        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def test_a_running_graph_refuses_what_cannot_change_and_answers_every_service(tmp_path):
    """A realtime stack at SCHED_FIFO: pacing and lockstep_command_delay are read-only, a
    realtime_factor change is taken; every node answers its parameter service, the sim its
    ~/reset, brake_trigger its ~/enable."""
    from std_srvs.srv import SetBool, Trigger

    out_path = tmp_path / 'stack.out'
    cmd = [str(resolve_executable('robbit_bringup', 'stack')), '--duration', '40']
    cmd += ['--runs-dir', str(tmp_path), '--name', 'services']
    with open(out_path, 'w') as out:
        stack = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT)
    answers = {}
    test_node = None
    try:
        end = time.monotonic() + 120
        # the control path at its real-time priority (or the line saying it cannot be)
        while not re.search(r'now at|normal priority', out_path.read_text()):
            assert stack.poll() is None and time.monotonic() < end, out_path.read_text()
            time.sleep(0.2)
        test_node = OutsideNode()
        sim = client_for(test_node, 'sim_node')
        ok, reason, _ = set_one(test_node, sim, 'pacing', 'max')
        assert not ok and 'read-only' in reason, reason
        ok, reason, _ = set_one(test_node, sim, 'lockstep_command_delay', 0)
        assert not ok and 'read-only' in reason, reason
        ok, _, answers['sim_node set realtime_factor'] = set_one(
            test_node, sim, 'realtime_factor', 1.0
        )
        assert ok
        for node in ('motor_driver', 'brake_trigger', 'recorder', 'mocap_node', 'gait_metrics'):
            client = client_for(test_node, node)
            start = time.monotonic()
            future = client.list_parameters()
            test_node.spin_until(future.done, timeout=ANSWER_WITHIN, what=f'{node} parameters')
            answers[f'{node} list_parameters'] = time.monotonic() - start
        for service, kind, request in (
            ('/robbit/sim_node/reset', Trigger, Trigger.Request()),
            ('/robbit/brake_trigger/enable', SetBool, SetBool.Request(data=True)),
        ):
            client = test_node.node.create_client(kind, service)
            assert client.wait_for_service(timeout_sec=30.0), service
            start = time.monotonic()
            future = client.call_async(request)
            test_node.spin_until(future.done, timeout=ANSWER_WITHIN, what=service)
            assert future.result().success
            answers[service] = time.monotonic() - start
    finally:
        if test_node is not None:
            test_node.close()
        stack.terminate()
        stack.wait(60)
    print('answers [s]:', {k: round(v, 3) for k, v in answers.items()})
    assert stack.returncode == 0, out_path.read_text()[-3000:]
