"""Config and environment checked before anything starts, in one line each, without a
traceback, and every executable answers --help without side effects (issue 22).

Each case is tried as a careless user would: the stack and the sweep as processes, their exit
code and output read back. None of them gets as far as starting a node."""

from __future__ import annotations

import contextlib
import os
import pathlib
import subprocess

import pytest

from robbit_common.testing import resolve_executable

STACK = ('robbit_bringup', 'stack')


def run(tmp_path, exe, *args, env=None, cwd=None, timeout=120):
    out = subprocess.run(
        [str(resolve_executable(*exe)), *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=cwd or tmp_path,
        env={**os.environ, **(env or {})},
    )
    text = out.stdout + out.stderr
    assert 'Traceback' not in text, text[-3000:]
    return out.returncode, text


def refused(tmp_path, *args, env=None) -> str:
    """The stack's one-line error for ``args`` (it must not start any node)."""
    code, text = run(tmp_path, STACK, '--duration', '1', *args, env=env)
    assert code == 1, text[-3000:]
    assert 'started' not in text, text[-3000:]
    lines = [line for line in text.splitlines() if line.startswith('stack: error:')]
    assert len(lines) == 1, text[-3000:]
    return lines[0]


@pytest.mark.parametrize('domain', ['-1', 'abc', '233'])
def test_a_bad_ros_domain_id_is_named(tmp_path, domain):
    line = refused(tmp_path, env={'ROS_DOMAIN_ID': domain})
    assert f"ROS_DOMAIN_ID='{domain}' is not a ROS domain id" in line


def test_a_config_section_for_no_node_is_refused_like_p(tmp_path):
    config = tmp_path / 'typo.yaml'
    config.write_text('/robbit/brake_triger:\n  ros__parameters:\n    torque: 0.2\n')
    line = refused(tmp_path, '--config', str(config))
    assert "section '/robbit/brake_triger' matches no node" in line
    assert "did you mean '/robbit/brake_trigger'" in line
    line = refused(tmp_path, '-p', 'brake_triger:torque:=0.2')
    assert 'unknown node' in line


def test_path_problems_are_one_line_each(tmp_path):
    a_file = tmp_path / 'a_file'
    a_file.write_text('')
    assert 'not a directory' in refused(tmp_path, '--runs-dir', str(a_file))
    assert 'cannot write there' in refused(tmp_path, '--runs-dir', '/proc/robbit-runs')
    assert 'cannot write there' in refused(tmp_path, '--record', '/proc/robbit/x.mcap')
    assert 'is not a file' in refused(tmp_path, '--config', str(tmp_path))
    assert 'does not exist' in refused(tmp_path, '--config', str(tmp_path / 'nope.yaml'))


@pytest.fixture
def read_only_dir(tmp_path):
    """A read-only file system (a bind mount; root can write into a chmod-ed directory)."""
    where = tmp_path / 'ro'
    where.mkdir()
    done = subprocess.run(
        ['mount', '--bind', '-o', 'ro', str(where), str(where)], capture_output=True
    )
    if done.returncode != 0:
        pytest.skip('no read-only bind mount here (needs root and mount)')
    yield where
    with contextlib.suppress(OSError):
        subprocess.run(['umount', str(where)], check=False)


def test_a_read_only_runs_dir_or_bag_is_refused(tmp_path, read_only_dir):
    line = refused(tmp_path, '--runs-dir', str(read_only_dir))
    assert 'Read-only file system' in line
    line = refused(tmp_path, '--record', str(read_only_dir / 'x.mcap'))
    assert 'Read-only file system' in line


def test_names_stay_inside_the_runs_dir(tmp_path):
    runs = tmp_path / 'runs'
    for name in ('../x', '/tmp/x', '..', 'a/b'):
        assert 'not a plain run name' in refused(tmp_path, '--runs-dir', str(runs), '--name', name)
    assert not (tmp_path / 'x.mcap').exists() and not (tmp_path / 'x.logs').exists()


def test_a_taken_name_is_refused_and_the_earlier_run_is_untouched(tmp_path):
    runs = tmp_path / 'runs'
    (runs / 'first.logs').mkdir(parents=True)
    log = runs / 'first.logs' / 'sim_node.log'
    log.write_text('the first run\n')
    bag = runs / 'first.mcap'
    bag.write_bytes(b'a bag')
    line = refused(tmp_path, '--runs-dir', str(runs), '--name', 'first')
    assert "run name 'first' is taken" in line
    assert log.read_text() == 'the first run\n' and bag.read_bytes() == b'a bag'
    assert sorted(p.name for p in (runs / 'first.logs').iterdir()) == ['sim_node.log']


def test_values_the_stack_sets_or_that_span_two_nodes_are_checked(tmp_path):
    assert 'use --pacing' in refused(tmp_path, '-p', 'sim_node:pacing:=max')
    line = refused(tmp_path, '-p', 'brake_trigger:setpoint_heartbeat:=0.06')
    assert 'must stay below motor_driver watchdog_timeout 0.05 s' in line


def test_a_sweep_says_its_size_first_and_refuses_an_unreasonable_one(tmp_path):
    out = tmp_path / 'sweep'
    code, text = run(
        tmp_path, ('robbit_analysis', 'sweep'),
        '--torque', '0.1:0.3:2000', '--impulse-limit', '0.04:0.07:2000',
        '--duration', '20', '--out', str(out),
    )  # fmt: skip
    assert code == 1
    assert 'sweep: 4000000 controls x 20 s' in text and 'estimated' in text
    assert 'refused' in text and '--yes' in text
    assert not out.exists()
    code, text = run(
        tmp_path, ('robbit_analysis', 'sweep'),
        '--torque', '0.2', '--impulse-limit', '0.05', '--duration', '1',
        '--out', str(out), '--scheduler', 'tcp://127.0.0.1:9', '--no-plot',
    )  # fmt: skip
    assert code == 1 and 'no Dask scheduler at tcp://127.0.0.1:9' in text


def _executables():
    from ament_index_python.packages import get_package_prefix

    found = []
    for package in ('robbit_bringup', 'robbit_sim', 'robbit_control', 'robbit_analysis'):
        lib = pathlib.Path(get_package_prefix(package), 'lib', package)
        found += [(package, p.name) for p in sorted(lib.iterdir()) if os.access(p, os.X_OK)]
    return found


@pytest.mark.parametrize('exe', _executables(), ids=lambda e: e[1])
def test_every_executable_answers_help_without_side_effects(tmp_path, exe):
    empty = tmp_path / 'cwd'
    empty.mkdir()
    code, text = run(tmp_path, exe, '--help', cwd=empty, timeout=60)
    assert code == 0, text[-2000:]
    assert 'usage:' in text
    assert list(empty.iterdir()) == []  # robbit-recorder --help wrote runs/run.mcap
