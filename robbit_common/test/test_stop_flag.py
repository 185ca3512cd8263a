"""robbit_common.stop_flag: a stop request from signals that a burst of them cannot deadlock."""

import signal
import subprocess
import sys
import textwrap
import time

from robbit_common.stop_flag import StopFlag, stop_on_signals

CHILD = textwrap.dedent(
    """
    import os, sys, time
    from robbit_common.stop_flag import stop_on_signals
    flag = stop_on_signals()
    print('ready', flush=True)
    end = time.monotonic() + 20
    while not flag.is_set() and time.monotonic() < end:
        os.stat('.')  # work between bytecodes, where the handlers run
    time.sleep(0.2)  # more signals arrive while the process winds down
    print('stopped', flag.signum, flush=True)
    """
)


def test_flag_records_the_first_signal():
    flag = StopFlag()
    assert not flag.is_set()
    flag.handler(signal.SIGTERM, None)
    flag.handler(signal.SIGINT, None)
    assert flag.is_set() and flag.signum == signal.SIGTERM
    flag.set()
    assert flag.is_set()


def test_a_burst_of_signals_stops_the_process_once():
    # The stack sends SIGINT twice; with a threading.Event the second handler, run inside the
    # first one's set(), waited for ever on the Event's lock (sim_node, ~1 stop in 20).
    proc = subprocess.Popen(
        [sys.executable, '-c', CHILD], stdout=subprocess.PIPE, text=True
    )  # fmt: skip
    try:
        assert proc.stdout.readline().strip() == 'ready'
        for _ in range(200):
            proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=30)
    finally:
        proc.kill()
    assert proc.returncode == 0
    assert out.split() == ['stopped', str(int(signal.SIGINT))]


def test_install_returns_the_flag_it_was_given():
    previous = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        flag = StopFlag()
        assert stop_on_signals(flag) is flag
        signal.raise_signal(signal.SIGTERM)
        deadline = time.monotonic() + 5
        while not flag.is_set() and time.monotonic() < deadline:
            time.sleep(0.01)
        assert flag.signum == signal.SIGTERM
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
