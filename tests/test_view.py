"""The live Foxglove view of a running stack, seen by a real WebSocket client.

`robbit-stack --view` runs every node plus the view process; the test connects with the
`websockets` package (tests/foxglove_client.py: the protocol and a protobuf reader driven by
the server's own schema), subscribes to what is advertised, decodes the SceneUpdate frames and
checks the disc against sim/state as the recorder wrote it (read back from the bag), and sets
brake_trigger's torque from the client: brake_trigger's parameter service reports it, and the
brake events after the change carry it.
"""

import asyncio
import math
from pathlib import Path
import socket
import subprocess
import time

from foxglove_client import FoxgloveClient
import pytest
import yaml

from robbit_common.testing import resolve_executable

pytestmark = pytest.mark.ros

NEW_TORQUE = 0.18  # [N*m]; robbit.yaml has 0.16
CONFIG = Path(__file__).resolve().parents[1] / 'robbit_bringup' / 'config' / 'robbit.yaml'


def event_torque(torque: float) -> float:
    """brake_trigger's `torque` as a BrakeEvent carries it: on the flywheel side."""
    from robbit_common import robot
    from robbit_control.motor import flywheel_torque

    trigger = yaml.safe_load(CONFIG.read_text())['/robbit/brake_trigger']['ros__parameters']
    # the gear ratio is the node's declared default (robbit_common.robot) unless the file sets it
    ratio = trigger.get('gear_ratio', robot.GEAR_RATIO)
    return flywheel_torque(torque, trigger['torque_reference'], ratio)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def _seconds(stamp: dict) -> int:
    return int(stamp.get('seconds', 0)) * 1_000_000_000 + int(stamp.get('nanos', 0))


def _vec(d: dict) -> tuple:
    return tuple(float(d.get(k, 0.0)) for k in ('x', 'y', 'z'))


def _quat(d: dict) -> tuple:
    return tuple(float(d.get(k, 0.0)) for k in ('x', 'y', 'z', 'w'))


async def watch(port, seconds_of_frames=6.0):
    client = await FoxgloveClient().connect(f'ws://127.0.0.1:{port}', timeout=90)
    try:
        # the first frame: the run has started (the sim starts after the graph is connected)
        n0 = await client.subscribe_all_once_flowing('/robbit/view/scene', 30, 90)
        first = time.monotonic()
        await client.receive_for(seconds_of_frames)
        rate = (len(client.messages['/robbit/view/scene']) - n0) / (time.monotonic() - first)
        await client.get_parameters([])
        await client.receive_for(
            5, until=lambda: '/robbit/brake_trigger.torque' in client.parameters
        )
        before = dict(client.parameters)
        await client.set_parameters({'/robbit/brake_trigger.torque': NEW_TORQUE})
        await client.receive_for(
            10,
            until=lambda: client.parameters.get('/robbit/brake_trigger.torque') == NEW_TORQUE,
        )
        set_sim_time = client.times[-1] * 1e-9
        await client.set_parameters({'/robbit/brake_trigger.impulse_limit': -1.0})
        await client.receive_for(5, until=lambda: client.statuses)
        await client.receive_for(4)  # brakes with the new torque
        return client, rate, before, set_sim_time
    finally:
        await client.close()


def test_stack_view_serves_scene_plots_time_and_parameters(tmp_path):
    from robbit_analysis.scene import (
        CYLINDER_TO_Y,
        Geometry,
        disc_centre,
        quaternion_multiply,
        world_quaternion,
    )
    from robbit_bag.reader import read_bag

    port = free_port()
    cmd = [
        str(resolve_executable('robbit_bringup', 'stack')),
        '--runs-dir', str(tmp_path), '--name', 'view', '--duration', '25',
        '--view', '--view-port', str(port),
    ]  # fmt: skip
    with open(tmp_path / 'stack.out', 'w') as out:
        stack = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT, text=True)
        try:
            client, rate, before, set_sim_time = asyncio.run(watch(port))
        finally:
            try:
                stack.wait(180)
            except subprocess.TimeoutExpired:
                stack.kill()
                stack.wait()
    log = (tmp_path / 'stack.out').read_text()
    assert stack.returncode == 0, log[-3000:]
    print(f'view: {rate:.1f} scene frames/s received')

    assert client.subprotocol == 'foxglove.sdk.v1'
    assert {
        '/robbit/view/scene',
        '/robbit/view/tf',
        '/robbit/sim/state',
        '/robbit/motor/state',
        '/robbit/brake/events',
        '/robbit/gait/metrics',
    } <= set(client.topics())
    assert client.channel('/robbit/view/scene')['schemaName'] == 'foxglove.SceneUpdate'
    assert client.times, 'no server time'

    # The disc of every frame against the recorded ground truth of the same instant.
    run = read_bag(tmp_path / 'view.mcap', ['sim/state', 'brake/events', 'gait/metrics'])
    state = run.topic('sim/state')
    by_stamp = {int(ns): i for i, ns in enumerate(state.stamp_ns)}
    x, y, phi = state.field('x'), state.field('y'), state.field('phi')
    geometry = Geometry()
    frames = client.decoded('/robbit/view/scene')
    assert len(frames) > 30
    checked = 0
    for log_time, update in frames:
        entities = {e['id']: e for e in update['entities']}
        body = entities['body']
        t_ns = _seconds(body['timestamp'])
        assert t_ns == log_time
        i = by_stamp.get(t_ns)
        if i is None:
            continue  # a sample the recorder did not get (best effort)
        cx, cy = disc_centre(geometry, x[i], y[i], phi[i])
        disc = body['cylinders'][0]
        assert _vec(disc['pose']['position']) == pytest.approx((cx, 0.0, cy), abs=1e-9)
        q = quaternion_multiply(world_quaternion(phi[i]), CYLINDER_TO_Y)
        assert _quat(disc['pose']['orientation']) == pytest.approx(q, abs=1e-9)
        # proto3 leaves out fields at their default (x = 0 at rest): _vec fills them in
        com_x, _, com_z = _vec(body['spheres'][0]['pose']['position'])
        assert (com_x, com_z) == pytest.approx((x[i], y[i]), abs=1e-9)
        checked += 1
    assert checked >= 0.9 * len(frames), (checked, len(frames))
    assert any('trail' in {e['id'] for e in u['entities']} for _, u in frames)
    assert any('mocap' in {e['id'] for e in u['entities']} for _, u in frames)
    # Server time is sim time: within the run's recorded span.
    assert state.stamp_ns[0] <= client.times[-1] <= state.stamp_ns[-1] + 1_000_000_000

    plots = dict(client.decoded('/robbit/sim/state'))
    assert plots and all('flywheel_velocity' in m for m in plots.values())
    torques = client.decoded('/robbit/motor/state')
    assert torques and all('torque_applied' in m for _, m in torques)
    assert client.decoded('/robbit/gait/metrics'), 'no online metrics'

    # The nodes' /diagnostics reports: the DiagnosticArray layout for Foxglove's panels, and
    # the run's health joined from them (issue 23)
    assert client.channel('/diagnostics')['schemaName'] == 'diagnostic_msgs/msg/DiagnosticArray'
    _, array = client.decoded('/diagnostics')[-1]
    names = {status['name'] for status in array['status']}
    assert {'/robbit/sim_node', '/robbit/brake_trigger', '/robbit/recorder'} <= names, names
    _, health = client.decoded('/robbit/view/health')[-1]
    assert health['real_time_factor'] > 0.5 and health['sim_paused'] is False
    encoder = health['streams']['/robbit/encoder']
    assert encoder['publisher'] == 'motor_driver' and encoder['sent'] > 1000
    assert encoder['delivered']['brake_trigger'] > 0.9  # samples received / expected
    rate = health['rates']['sim_node /robbit/hw/motor/feedback [Hz]']  # per wall second
    assert 500 < rate < 1500, rate

    # Parameters: read from brake_trigger, set from the viewer, a bad value refused.
    assert before['/robbit/brake_trigger.torque'] == pytest.approx(0.16)
    assert before['/robbit/brake_trigger.impulse_limit'] == pytest.approx(0.059)
    assert client.parameters['/robbit/brake_trigger.torque'] == NEW_TORQUE
    assert client.parameters['/robbit/brake_trigger.impulse_limit'] == pytest.approx(0.059)
    assert any('impulse_limit' in s['message'] for s in client.statuses), client.statuses
    events = run.topic('brake/events')
    late = [
        (t, torque)
        for t, torque in zip(events.t, events.field('torque'))
        if t > set_sim_time + 0.5
    ]
    assert late, 'no brake after the torque change'
    expected = event_torque(NEW_TORQUE)
    assert all(math.isclose(torque, expected) for _, torque in late), (expected, late)
