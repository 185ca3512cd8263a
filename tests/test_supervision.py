"""A graph never outlives its supervisor (issue 22): however the stack (or a launch process)
dies, every node makes the robot safe and exits; SIGHUP is a clean stop.

Real processes, real signals: the stack is started in a session of its own, as from a terminal,
and killed with SIGKILL (it, then its whole process group); the bag is read back with rosbags.
The nodes' exit times are printed (the issue's figure is 2 s; measured under quiet in the
closing note), the tests assert that they go, that the last motor command in the bag is zero
and that the bag is whole.
"""

from __future__ import annotations

import json
import os
import pathlib
import re
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from robbit_common.supervision import ENV, supervised_env
from robbit_common.testing import resolve_executable

pytestmark = pytest.mark.ros

GONE_WITHIN = 15.0  # [s] the test's bound on a node's exit (loaded host; the target is 2 s)


def alive(pid: int) -> bool:
    try:
        with open(f'/proc/{pid}/stat') as stat:
            return stat.read().rsplit(')', 1)[1].split()[0] != 'Z'
    except OSError:
        return False


def wait_gone(pids, timeout: float = GONE_WITHIN) -> float:
    """Seconds until every pid has exited (AssertionError naming the survivors)."""
    start = time.monotonic()
    while time.monotonic() - start < timeout:
        if not any(alive(p) for p in pids):
            return time.monotonic() - start
        time.sleep(0.02)
    left = [p for p in pids if alive(p)]
    raise AssertionError(f'still running {timeout:g} s after the supervisor died: {left}')


class Stack:
    """robbit-stack in a session of its own (as a terminal's job), its output in a file."""

    def __init__(self, tmp_path: pathlib.Path, name: str, *args):
        self.out_path = tmp_path / f'{name}.out'
        self.bag = tmp_path / f'{name}.mcap'
        self.summary = tmp_path / f'{name}.json'
        self._out = open(self.out_path, 'w')  # noqa: SIM115 - closed in close()
        cmd = [
            str(resolve_executable('robbit_bringup', 'stack')),
            '--duration', '60', '--name', name, '--runs-dir', str(tmp_path),
            '--summary-json', str(self.summary), *args,
        ]  # fmt: skip
        self.proc = subprocess.Popen(
            cmd,
            stdout=self._out,
            stderr=subprocess.STDOUT,
            env={**os.environ, 'PYTHONUNBUFFERED': '1'},
            start_new_session=True,
        )

    def output(self) -> str:
        if not self._out.closed:
            self._out.flush()
        return self.out_path.read_text(errors='replace')

    def wait_for(self, pattern: str, timeout: float = 120.0) -> str:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            text = self.output()
            if re.search(pattern, text):
                return text
            assert self.proc.poll() is None, text
            time.sleep(0.1)
        raise AssertionError(f'no {pattern!r} in:\n{self.output()}')

    def children(self) -> dict[str, int]:
        return {n: int(p) for n, p in re.findall(r'started (\w+) \(pid (\d+)', self.output())}

    def hopping(self) -> dict[str, int]:
        """Wait until the graph runs and the robot hops; the children's pids."""
        self.wait_for(r'stack: t=  5\.0 s')
        return self.children()

    def close(self) -> None:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)
        self.proc.wait(10)
        self._out.close()
        for pid in self.children().values():
            if alive(pid):
                os.kill(pid, signal.SIGKILL)


def last_commands(bag: pathlib.Path):
    """(last hw/motor/command current [mA], last torque setpoint [N*m], messages) of a bag."""
    from rosbags.highlevel import AnyReader

    last, count = {}, 0
    with AnyReader([bag]) as reader:
        for connection, _, raw in reader.messages():
            count += 1
            if connection.topic in ('/robbit/hw/motor/command', '/robbit/motor/torque_setpoint'):
                last[connection.topic] = reader.deserialize(raw, connection.msgtype)
    return (
        last['/robbit/hw/motor/command'].current_ma,
        last['/robbit/motor/torque_setpoint'].torque,
        count,
    )


@pytest.mark.parametrize('how', ['the stack', 'its process group'])
def test_sigkill_of_the_stack_stops_every_node_safely(tmp_path, how):
    stack = Stack(tmp_path, 'killed')
    try:
        pids = stack.hopping()
        assert set(pids) >= {'sim_node', 'motor_driver', 'brake_trigger', 'recorder'}, pids
        if how == 'the stack':
            os.kill(stack.proc.pid, signal.SIGKILL)
        else:
            os.killpg(stack.proc.pid, signal.SIGKILL)
        gone = wait_gone(pids.values())
        print(f'SIGKILL of {how}: every node gone {gone:.2f} s later')
    finally:
        stack.close()
    current, torque, messages = last_commands(stack.bag)
    assert messages > 1000
    assert current == 0 and torque == 0.0, (current, torque)


def test_sighup_is_a_clean_stop(tmp_path):
    stack = Stack(tmp_path, 'hangup')
    try:
        pids = stack.hopping()
        # what a closed terminal does: SIGHUP to the job's process group
        os.killpg(stack.proc.pid, signal.SIGHUP)
        code = stack.proc.wait(60)
        gone = wait_gone(pids.values())
        print(f'SIGHUP: the stack exited {code}, its nodes gone {gone:.2f} s after it')
    finally:
        stack.close()
    out = stack.output()
    assert code == 0, out[-3000:]
    assert 'SIGHUP received, stopping the graph' in out and 'run summary' in out
    assert 'exited early' not in out
    summary = json.loads(stack.summary.read_text())
    assert summary['health']['watchdog_trips'] == 0
    current, torque, _ = last_commands(stack.bag)
    assert current == 0 and torque == 0.0


# What a launch process does for the nodes (launch_ros Node with the launch file's
# additional_env): start them as its children with the supervisor's pid in their environment;
# launch itself is not installable here (no wheels), so this stands in for it.
LAUNCHER = textwrap.dedent(
    """
    import json, os, subprocess, sys, time
    from robbit_common.supervision import supervised_env
    runs = json.loads(sys.argv[1])  # [[command, log path], ...]
    env = {**os.environ, **supervised_env()}
    children = [
        subprocess.Popen(cmd, env=env, stdout=open(log, 'w'), stderr=subprocess.STDOUT)
        for cmd, log in runs
    ]
    print(json.dumps([c.pid for c in children]), flush=True)
    time.sleep(600)
    """
)


def test_nodes_of_a_launch_process_that_dies_stop_safely(tmp_path, test_node):
    from robbit_common.qos import contract_qos
    from robbit_msgs.msg import HwMotorCommand

    runs = [
        [
            [str(resolve_executable(package, executable)), '--ros-args', '-r', '__ns:=/robbit',
             '-p', 'use_sim_time:=false'],
            str(tmp_path / f'{executable}.log'),
        ]
        for package, executable in (('robbit_control', 'motor_driver'), ('robbit_sim', 'sim_node'))
    ]  # fmt: skip
    got = []
    sub = test_node.node.create_subscription(
        HwMotorCommand, 'hw/motor/command', got.append, contract_qos('hw/motor/command', 100)
    )
    launcher = subprocess.Popen(
        [sys.executable, '-c', LAUNCHER, json.dumps(runs)],
        stdout=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        pids = json.loads(launcher.stdout.readline())
        test_node.wait_for_publishers(sub, timeout=60.0)
        # the sim stepping (its feedback reaches the driver, whose encoder goes out): both run
        from rclpy.qos import qos_profile_sensor_data

        from robbit_msgs.msg import EncoderState

        encoder = []
        test_node.node.create_subscription(
            EncoderState, 'encoder', encoder.append, qos_profile_sensor_data
        )
        test_node.spin_until(lambda: len(encoder) > 10, timeout=60.0, what='encoder samples')
        os.kill(launcher.pid, signal.SIGKILL)  # the launch process alone, as kill -9 does
        gone = wait_gone(pids)
        print(f'launch process killed: its nodes gone {gone:.2f} s later')
    finally:
        if launcher.poll() is None:
            os.killpg(launcher.pid, signal.SIGKILL)
        launcher.wait(10)
        for pid in locals().get('pids', []):  # never leave a node behind in the domain
            if alive(pid):
                os.kill(pid, signal.SIGKILL)
    driver_log = pathlib.Path(runs[0][1]).read_text()
    assert 'zero current commanded on shutdown' in driver_log, driver_log[-2000:]
    assert 'final: sim time' in pathlib.Path(runs[1][1]).read_text()
    test_node.spin_for(0.5)
    assert got and got[-1].current_ma == 0


def test_supervision_is_opt_in_and_names_the_parent():
    assert supervised_env(1234) == {ENV: '1234'}
    # a child whose parent is not the named supervisor (it died first) stops at once
    probe = subprocess.run(
        [
            sys.executable,
            '-c',
            'import time; from robbit_common.supervision import watch_supervisor\n'
            'watch_supervisor(); time.sleep(10); print("still here")',
        ],
        env={**os.environ, ENV: '1'},  # pid 1 is never this test's pid
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert probe.returncode == -signal.SIGTERM and 'still here' not in probe.stdout
    # without the variable nothing changes
    probe = subprocess.run(
        [
            sys.executable,
            '-c',
            'from robbit_common.supervision import watch_supervisor\nprint(watch_supervisor())',
        ],
        env={k: v for k, v in os.environ.items() if k != ENV},
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert probe.stdout.strip() == 'None'
