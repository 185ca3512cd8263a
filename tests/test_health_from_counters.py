"""The run's health comes from the counters the nodes report on /diagnostics, never from their
logs (issue 22): with the runs directory on a full disk the log pumps died with tracebacks and
the summary said `watchdog trips 0, encoder-timeout trips 0`, exit 0, where the same run with
writable logs had 30 and 21.

A real stack whose runs directory is a tiny tmpfs (full after a few log lines; the bag goes
elsewhere), a real trip (brake_trigger stopped with SIGSTOP for 0.4 s: motor_driver gets no
setpoint for longer than its 50 ms watchdog), and the summary read back."""

from __future__ import annotations

import contextlib
import json
import os
import re
import signal
import subprocess
import time

import pytest

from robbit_common.testing import resolve_executable

pytestmark = pytest.mark.ros


@pytest.fixture
def full_disk(tmp_path):
    where = tmp_path / 'full'
    where.mkdir()
    done = subprocess.run(
        ['mount', '-t', 'tmpfs', '-o', 'size=8k', 'tmpfs', str(where)], capture_output=True
    )
    if done.returncode != 0:
        pytest.skip(f'no tmpfs mount here (needs root): {done.stderr.decode().strip()}')
    yield where
    with contextlib.suppress(OSError):
        subprocess.run(['umount', '-l', str(where)], check=False)


def test_a_run_whose_logs_cannot_be_written_still_reports_its_trips(tmp_path, full_disk):
    summary_path = tmp_path / 'summary.json'
    out_path = tmp_path / 'stack.out'
    cmd = [str(resolve_executable('robbit_bringup', 'stack')), '--duration', '12']
    cmd += ['--runs-dir', str(full_disk), '--name', 'full', '--record', str(tmp_path / 'b.mcap')]
    cmd += ['--summary-json', str(summary_path)]
    with open(out_path, 'w') as out:
        stack = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT)
    try:
        end = time.monotonic() + 120
        while 'stack: t=  5.0 s' not in out_path.read_text():
            assert stack.poll() is None and time.monotonic() < end, out_path.read_text()
            time.sleep(0.1)
        brake = int(re.search(r'started brake_trigger \(pid (\d+)', out_path.read_text())[1])
        os.kill(brake, signal.SIGSTOP)
        time.sleep(0.4)
        os.kill(brake, signal.SIGCONT)
        code = stack.wait(120)
    finally:
        if stack.poll() is None:
            stack.kill()
    out = out_path.read_text()
    assert code == 0, out[-3000:]
    assert 'Traceback' not in out and 'Exception in thread' not in out, out[-3000:]
    assert 'cannot write the log of' in out  # said once per node, the run went on
    health = json.loads(summary_path.read_text())['health']
    assert health['watchdog_trips'] >= 1, health
    assert f'watchdog trips {health["watchdog_trips"]}' in out
    assert health['feedback_samples'] and health['samples_at_controller'], health
