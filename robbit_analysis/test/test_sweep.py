"""Tests of the sweep: its control cycle is the brake trigger's, Dask equals local, resume.

Runs are short (1-2 s of simulated time, a handful of robots) so the file stays fast; the
Dask test starts a real LocalCluster on the loopback interface.
"""

import ast
import csv
import os
from pathlib import Path
import signal
import subprocess
import sys
import time

from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
import pytest

physics = pytest.importorskip('robbit_sim.physics')
msi = pytest.importorskip('robbit_control.msi')

from robbit_analysis import sweep  # noqa: E402

TORQUE = np.array([0.16, 0.3, 0.2, 0.25])
LIMIT = np.array([0.059, 0.055, 0.05, 0.065])


def test_parse_range_and_cli_errors(capsys):
    assert sweep.parse_range('0.1:0.3:3', 'x') == pytest.approx([0.1, 0.2, 0.3])
    assert sweep.parse_range('0.2', 'x') == pytest.approx([0.2])
    for bad in ('0.1:0.3', '0.1:0.3:0', 'a:b:c', 'nan'):
        with pytest.raises(Exception, match=r'expected A or A:B:N|finite'):
            sweep.parse_range(bad, '--torque')
    with pytest.raises(SystemExit) as exc:
        sweep.main(
            [
                '--torque',
                '0.1:0.2',
                '--impulse-limit',
                '0.05',
                '--duration',
                '1',
                '--out',
                '/tmp/never',
            ]
        )
    assert exc.value.code == 2
    assert '--torque: expected A or A:B:N' in capsys.readouterr().err


def test_brake_trigger_runs_the_same_cycle():
    """brake_trigger's state machine is robbit_control.msi.MsiCycle (checked in the sources):
    the node takes its cycle from lock_prediction.make_cycle, which builds MsiCycle (plain) or
    CompensatedCycle around an inner MsiCycle."""
    import robbit_control

    package = Path(robbit_control.__file__).parent
    if not (package / 'brake_trigger.py').exists():
        pytest.skip('brake_trigger not present')

    def imported(name, module):
        tree = ast.parse((package / name).read_text())
        names = {
            alias.name
            for node in ast.walk(tree)
            if isinstance(node, ast.ImportFrom) and node.module == module
            for alias in node.names
        }
        calls = {getattr(n.func, 'id', '') for n in ast.walk(tree) if isinstance(n, ast.Call)}
        return names, calls

    names, calls = imported('brake_trigger.py', 'robbit_control.lock_prediction')
    assert 'make_cycle' in names and 'make_cycle' in calls
    names, calls = imported('lock_prediction.py', 'robbit_control.msi')
    assert 'MsiCycle' in names and 'MsiCycle' in calls


def test_sweep_brake_times_equal_a_single_robot_cycle():
    """The batch sweep and a one-robot loop (what brake_trigger does per encoder sample, here
    with ideal sensing at every physics step) give identical brake times."""
    rows, events = sweep.simulate_chunk(
        TORQUE[:2],
        LIMIT[:2],
        duration=2.0,
        window=1.0,
        return_events=True,
        torque_reference='flywheel',  # the torques below are the flywheel's
    )
    robot = physics.RobotParams()
    for j in range(2):
        sim = physics.Simulator(robot, 1)
        cycle = msi.MsiCycle(
            msi.MsiParams(
                torque=float(TORQUE[j]),
                impulse_limit=float(LIMIT[j]),
                impulse_gain=robot.impulse_gain,
            ),
            1,
        )
        times = []
        for _ in range(round(2.0 / robot.dt)):
            out = cycle.update(sim.t, float(sim.u[0, 3]))
            if out.triggered[0]:
                times.append(sim.t)
            sim.step(out.torque, out.brake)
        assert len(times) >= 3
        assert [e[0] for e in events[j]] == times
        assert rows[j]['first_brake_time'] == times[0]


@pytest.mark.parametrize('brake_model', ['ideal', 'servo'])
def test_compiled_sweep_csv_equals_the_reference(tmp_path, brake_model):
    """The compiled chunk (physics + MSI cycle in one numba call) writes the same sweep.csv
    as the numpy Simulator stepped with MsiCycle, byte for byte."""
    torque = np.array([0.12, 0.16, 0.3, 0.2, 0.25, 0.1])
    limit = np.array([0.045, 0.059, 0.055, 0.05, 0.065, 0.07])
    kwargs = dict(
        duration=3.0,
        window=1.5,
        chunk_size=3,
        workers=2,
        progress=False,
        robot={'brake_model': brake_model},
    )
    ref, _ = sweep.run_sweep(torque, limit, out_dir=tmp_path / 'numpy', backend='numpy', **kwargs)
    fast, _ = sweep.run_sweep(torque, limit, out_dir=tmp_path / 'numba', backend='numba', **kwargs)
    assert fast == ref
    assert (tmp_path / 'numba' / 'sweep.csv').read_text() == (
        tmp_path / 'numpy' / 'sweep.csv'
    ).read_text()
    assert sum(float(r['hop_frequency']) > 0 for r in ref) >= 4


@settings(max_examples=15, deadline=None)
@given(
    torque=st.lists(st.floats(0.05, 0.4), min_size=1, max_size=3),
    limit=st.floats(0.02, 0.08),
    hold=st.floats(0.0, 0.2),
    release_share=st.floats(0.0, 1.0),
    brake_model=st.sampled_from(['ideal', 'servo']),
)
def test_random_controls_give_the_same_rows_and_brake_events(
    torque, limit, hold, release_share, brake_model
):
    args = (np.array(torque), np.full(len(torque), limit))
    kwargs = dict(
        duration=1.2,
        window=0.6,
        robot={'brake_model': brake_model},
        hold_time=hold,
        release_delay=hold * release_share,
        return_events=True,
    )
    ref_rows, ref_events = sweep.simulate_chunk(*args, backend='numpy', **kwargs)
    rows, events = sweep.simulate_chunk(*args, backend='numba', **kwargs)
    assert [[e[0] for e in ev] for ev in events] == [[e[0] for e in ev] for ev in ref_events]
    for ev, ref_ev in zip(events, ref_events, strict=True):
        got, want = np.reshape(ev, (-1, 3)), np.reshape(ref_ev, (-1, 3))
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    assert sweep._rows_to_csv(rows, sweep.SWEEP_COLUMNS) == sweep._rows_to_csv(
        ref_rows, sweep.SWEEP_COLUMNS
    )


def _read(path):
    with open(path, newline='') as f:
        return list(csv.DictReader(f))


def test_dask_local_cluster_equals_local(tmp_path):
    distributed = pytest.importorskip('distributed')
    kwargs = dict(duration=1.0, window=0.5, chunk_size=2, progress=False)
    local_rows, _ = sweep.run_sweep(TORQUE, LIMIT, out_dir=tmp_path / 'local', workers=1, **kwargs)
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host='127.0.0.1', dashboard_address=None
    ) as cluster:
        dask_rows, computed = sweep.run_sweep(
            TORQUE, LIMIT, out_dir=tmp_path / 'dask', scheduler=cluster.scheduler_address, **kwargs
        )
    assert computed == [0, 1]
    assert dask_rows == local_rows
    assert (tmp_path / 'dask' / 'sweep.csv').read_text() == (
        tmp_path / 'local' / 'sweep.csv'
    ).read_text()


def test_interrupted_sweep_resumes(tmp_path):
    """Kill a CLI run after its first chunk, re-run: finished chunks are not recomputed."""
    out = tmp_path / 'run'
    args = [
        '--torque',
        '0.16:0.3:4',
        '--impulse-limit',
        '0.055',
        '--duration',
        '1.5',
        '--window',
        '0.5',
        '--chunk-size',
        '1',
        '--workers',
        '1',
        '--no-plot',
        '--no-progress',
        '--backend',
        'numpy',  # slow enough to be interrupted; the resume below computes with numba
        '--torque-reference',
        'flywheel',  # the sweep this test was timed with
        '--out',
        str(out),
    ]
    env = dict(os.environ)
    proc = subprocess.Popen(
        [sys.executable, '-m', 'robbit_analysis.sweep', *args],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        # a test run started in the background by a shell inherits SIGINT ignored, and Python
        # then keeps it ignored: the sweep ran to its end (the test failed only in such runs)
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    first = out / 'chunks' / 'chunk-00000.csv'
    deadline = time.monotonic() + 60
    while not first.exists() and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.02)
    proc.send_signal(signal.SIGINT)
    proc.wait(timeout=30)
    assert first.exists()
    done_before = sorted(p.name for p in (out / 'chunks').glob('chunk-*.csv'))
    assert 1 <= len(done_before) < 4, 'the run was not interrupted mid-way'
    stamps = {name: (out / 'chunks' / name).stat().st_mtime_ns for name in done_before}

    def run(out_dir):
        return sweep.run_sweep(
            np.linspace(0.16, 0.3, 4),
            np.full(4, 0.055),
            duration=1.5,
            out_dir=out_dir,
            window=0.5,
            chunk_size=1,
            workers=1,
            progress=False,
            robot={'brake_model': 'ideal', 'mass_model': 'total'},
            torque_reference='flywheel',
        )

    rows, computed = run(out)
    finished = {int(name[6:11]) for name in done_before}
    assert set(computed) == set(range(4)) - finished
    for name, stamp in stamps.items():
        assert (out / 'chunks' / name).stat().st_mtime_ns == stamp
    assert len(rows) == 4
    # A fresh run of the same sweep gives the same table as the resumed one.
    fresh, _ = run(tmp_path / 'fresh')
    assert fresh == rows
    assert _read(out / 'sweep.csv') == rows


def test_sweep_runs_the_robot_of_a_config_file(tmp_path, capsys):
    """--config (robbit-identify's identified.yaml): the sim_node section's physics and its
    torque constant as a gain, the same rows as that robot swept with the torque scaled."""
    import yaml

    from robbit_common import robot as constants

    config = {
        '/robbit/sim_node': {
            'ros__parameters': {
                'physics': {'eccentricity': 0.09, 'body_inertia': 0.0033},
                'epos2': {'torque_constant': constants.TORQUE_CONSTANT * 1.25},
            }
        }
    }
    path = tmp_path / 'identified.yaml'
    path.write_text(yaml.safe_dump(config))
    argv = ['--impulse-limit', '0.059', '--duration', '2', '--window', '1', '--no-plot']
    argv += ['--no-progress']
    assert (
        sweep.main(
            ['--torque', '0.16', *argv, '--config', str(path), '--out', str(tmp_path / 'a')]
        )
        == 0
    )
    sweep.run_sweep(
        np.array([0.16 * 1.25]), np.array([0.059]), 2.0, tmp_path / 'b', window=1.0,
        robot={'eccentricity': 0.09, 'body_inertia': 0.0033}, progress=False,
    )  # fmt: skip
    rows = []
    for out in ('a', 'b'):
        with open(tmp_path / out / 'sweep.csv') as f:
            rows.append([{k: v for k, v in r.items() if k != 'torque'} for r in csv.DictReader(f)])
    assert len(rows[0]) == 1 and float(rows[0][0]['hop_frequency']) > 0
    assert rows[0] == rows[1]
    path.write_text('sim_node: [1, 2]')
    with pytest.raises(SystemExit):
        sweep.main(
            ['--torque', '0.16', *argv, '--config', str(path), '--out', str(tmp_path / 'c')]
        )
    assert 'no /robbit/sim_node ros__parameters section' in capsys.readouterr().err
