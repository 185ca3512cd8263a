"""The whole simulated robot started by `ros2 run robbit_bringup stack`, as a user would."""

import json
import os
import pathlib
import re
import subprocess

import pytest

from robbit_common.testing import resolve_executable

pytestmark = pytest.mark.ros


def run_stack(tmp_path, *args, name='run', timeout=300):
    summary = tmp_path / f'{name}.json'
    cmd = [
        str(resolve_executable('robbit_bringup', 'stack')),
        '--runs-dir', str(tmp_path),
        '--name', name,
        '--summary-json', str(summary),
        *args,
    ]  # fmt: skip
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    pids = [int(p) for p in re.findall(r'started \w+ \(pid (\d+)[,)]', out.stdout)]
    return out, (json.loads(summary.read_text()) if summary.exists() else None), pids


def brake_events(bag):
    from rosbags.highlevel import AnyReader

    with AnyReader([bag]) as reader:
        connections = [c for c in reader.connections if c.topic == '/robbit/brake/events']
        return [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages(connections)]


def lock_impulses(bag, gain=3e-3 * 1.5e-3 / 4.5e-3):
    """Impulse at each brake lock, sim truth: I_S*I_R/(I_S+I_R) * sim/state's flywheel speed
    on the last state before each brake_locked rising edge [N*m*s]."""
    from rosbags.highlevel import AnyReader

    locks, prev = [], None
    with AnyReader([bag]) as reader:
        connections = [c for c in reader.connections if c.topic == '/robbit/sim/state']
        for c, _, raw in reader.messages(connections):
            msg = reader.deserialize(raw, c.msgtype)
            if prev is not None and msg.brake_locked and not prev.brake_locked:
                locks.append(gain * abs(prev.flywheel_velocity))
            prev = msg
    return locks


def assert_no_child_left(pids):
    assert pids, 'the stack reported no child pids'
    for pid in pids:
        alive = os.path.exists(f'/proc/{pid}')
        if alive:
            with open(f'/proc/{pid}/stat') as f:
                alive = f.read().split()[2] != 'Z'
        assert not alive, f'child pid {pid} is still running after the stack exited'


def test_full_stack_hops_forward_for_10_s(tmp_path):
    out, summary, pids = run_stack(tmp_path, '--duration', '10', '--pacing', 'realtime')
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    assert 'exited early' not in out.stdout
    assert_no_child_left(pids)
    # realtime: the control path, and only it, runs with raised priority (SCHED_FIFO, or nice
    # where the user may not have real-time priority)
    raised = {
        name: scheduling
        for names, scheduling in re.findall(
            r'stack: ([\w, ]+) now at (SCHED_FIFO \d+|nice -?\d+) \(t = ', out.stdout
        )
        for name in names.split(', ')
    }
    if raised or 'control-path nodes run at normal priority' not in out.stdout:
        assert set(raised) == {'sim_node', 'motor_driver', 'brake_trigger'}, out.stdout[:2000]
    assert summary['sim_time'] >= 10.0
    assert summary['hops'] >= 5, summary
    assert summary['distance'] > 0.2, summary
    events = brake_events(tmp_path / 'run.mcap')
    assert len(events) == summary['hops']
    limit = 0.059  # robbit.yaml's brake_trigger impulse_limit
    assert all(e.impulse >= limit for e in events), [e.impulse for e in events]


def test_lockstep_runs_give_identical_brake_times(tmp_path):
    times = []
    for name in ('a', 'b'):
        out, _, _ = run_stack(tmp_path, '--duration', '5', '--pacing', 'lockstep', name=name)
        assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
        events = brake_events(tmp_path / f'{name}.mcap')
        # the run is 5 s of sim time; the sim steps on a little while the stack stops it, and
        # how far depends on wall timing: only the brakes within the 5 s are the run's.
        # Sorted: the bag holds them in arrival order, and a reliable event whose first
        # delivery was lost (two participants that discovered each other late on a loaded
        # host) comes with the writer's next heartbeat, up to 3 s later (CI: 0.571 s after 3.505 s)
        times.append(
            sorted(
                (e.header.stamp.sec, e.header.stamp.nanosec)
                for e in events
                if (e.header.stamp.sec, e.header.stamp.nanosec) < (5, 0)
            )
        )
    assert len(times[0]) >= 2
    assert times[0] == times[1]


def test_compensated_trigger_locks_at_the_limit_in_lockstep(tmp_path):
    # issue 15: the impulse at the lock (sim truth), demo control, after the first two hops,
    # within 2 % of dzeta_lim (bench/bench_lock_impulse.py measures the distribution)
    out, summary, _ = run_stack(
        tmp_path, '--duration', '6', '--pacing', 'lockstep',
        '-p', 'sim_node:state_publish_rate:=1000.0',
    )  # fmt: skip
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    limit = 0.059  # robbit.yaml's brake_trigger impulse_limit
    locks = lock_impulses(tmp_path / 'run.mcap')
    assert len(locks) >= 8, (locks, summary)
    errors = [(impulse - limit) / limit for impulse in locks[2:]]
    assert max(abs(e) for e in errors) <= 0.02, errors


def test_stack_rejects_bad_arguments_in_one_line(tmp_path):
    out, _, _ = run_stack(tmp_path, '--duration', '-1')
    assert out.returncode == 2 and '--duration must be a positive' in out.stderr
    out, _, _ = run_stack(tmp_path, '--duration', '1', '--config', str(tmp_path / 'nope.yaml'))
    assert out.returncode == 1 and 'does not exist' in out.stderr


def cpus_of(pid: int) -> set[int]:
    """The CPUs every thread of ``pid`` may run on (their union; one set when they agree)."""
    found = set()
    for tid in os.listdir(f'/proc/{pid}/task'):
        found |= os.sched_getaffinity(int(tid))
    return found


@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason='one CPU: nothing to place')
def test_the_control_path_shares_one_cpu_and_the_rest_the_others(tmp_path):
    """Issue 22: a vCPU the hypervisor takes away freezes what runs on it. The 1 kHz chain
    (sim_node, motor_driver, brake_trigger) on one CPU freezes together, sim time included;
    spread over two, one link stopped while the others ran on and the watchdogs tripped."""
    import time

    out_path = tmp_path / 'stack.out'
    cmd = [str(resolve_executable('robbit_bringup', 'stack')), '--duration', '30']
    cmd += ['--runs-dir', str(tmp_path), '--name', 'placed']
    with open(out_path, 'w') as out:
        stack = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT)
    try:
        end = time.monotonic() + 120
        while not re.search(r'now at|normal priority', out_path.read_text()):
            assert stack.poll() is None and time.monotonic() < end, out_path.read_text()
            time.sleep(0.2)
        text = out_path.read_text()
        pids = {n: int(p) for n, p in re.findall(r'started (\w+) \(pid (\d+)', text)}
        placed = {name: cpus_of(pid) for name, pid in pids.items()}
    finally:
        stack.terminate()
        stack.wait(60)
    if "already runs another stack's control path" in text:
        pytest.skip('every CPU of this host carries the control path of another stack now')
    control = {frozenset(placed[n]) for n in ('sim_node', 'motor_driver', 'brake_trigger')}
    assert len(control) == 1, placed
    (chain,) = control
    assert len(chain) == 1, placed
    for name in ('recorder', 'mocap_node', 'gait_metrics'):
        assert placed[name] and not placed[name] & chain, placed
    match = re.search(r'stack: the control path \(([\w, ]+)\) on CPU (\d+)', text)
    assert match and int(match.group(2)) in chain, text[:2000]


@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason='one CPU: nothing to place')
def test_lockstep_keeps_the_control_path_cpu_awake(tmp_path):
    """Issue 22: the lockstep handshake is a chain of wake-ups on the control path's CPU, and
    on a VM an idle vCPU halts (each wake-up then a trip through the hypervisor): the speed
    depended on how busy the host was (0.35-1.9x). A SCHED_IDLE busy loop on that CPU, which
    takes no time any task wants, keeps it awake while the run lasts."""
    import time

    out_path = tmp_path / 'stack.out'
    cmd = [str(resolve_executable('robbit_bringup', 'stack')), '--duration', '20']
    cmd += ['--runs-dir', str(tmp_path), '--name', 'awake', '--pacing', 'lockstep']
    with open(out_path, 'w') as out:
        stack = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT)
    try:
        end = time.monotonic() + 120
        while 'graph connected' not in out_path.read_text():
            assert stack.poll() is None and time.monotonic() < end, out_path.read_text()
            time.sleep(0.2)
        text = out_path.read_text()
        nodes = {int(p) for p in re.findall(r'started \w+ \(pid (\d+)', text)}
        children = pathlib.Path(f'/proc/{stack.pid}/task/{stack.pid}/children').read_text()
        children = children.split()
        others = [int(c) for c in children if int(c) not in nodes]
        spinners = [p for p in others if os.sched_getscheduler(p) == os.SCHED_IDLE]
        sim = int(re.search(r'started sim_node \(pid (\d+)', text)[1])
        placed = os.sched_getaffinity(sim)
        spinner_cpus = [os.sched_getaffinity(p) for p in spinners]
    finally:
        stack.terminate()
        stack.wait(60)
    if "already runs another stack's control path" in text:
        pytest.skip('every CPU of this host carries the control path of another stack now')
    assert 'kept awake for the handshake' in text, text[:2000]
    assert spinner_cpus == [placed] and len(placed) == 1, (spinner_cpus, placed)
    for pid in spinners:  # gone with the run
        stat = pathlib.Path(f'/proc/{pid}/stat')
        assert not stat.exists() or stat.read_text().rsplit(')', 1)[1].split()[0] == 'Z'
