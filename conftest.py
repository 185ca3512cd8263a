"""Test-run set-up shared by every test directory.

Each pytest run takes a ROS_DOMAIN_ID of its own (an exclusive lock file per id), so two runs
on one machine never see each other's topics; discovery stays on this host.
"""

import fcntl
import os
import random

import pytest

_domain_lock = None


def _claim_domain_id() -> int:
    global _domain_lock
    ids = list(range(1, 101))  # Fast DDS: domain ids up to 232; keep well inside the port map
    random.shuffle(ids)
    for domain in ids:
        handle = open(f'/tmp/robbit-ros-domain-{domain}.lock', 'w')  # noqa: SIM115 - held
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            handle.close()
            continue
        _domain_lock = handle  # held for the whole run, released when the process exits
        return domain
    raise RuntimeError('no free ROS_DOMAIN_ID in 1..100: too many concurrent test runs')


def pytest_configure(config):
    os.environ['ROS_DOMAIN_ID'] = str(_claim_domain_id())
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ.pop('ROS_LOCALHOST_ONLY', None)
    os.environ.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')


def pytest_report_header(config):
    return f'ROS_DOMAIN_ID={os.environ.get("ROS_DOMAIN_ID")} (claimed for this run)'


@pytest.fixture
def ros_processes(tmp_path):
    """Start node processes with `start(pkg, exe, ...)`; all are stopped after the test."""
    from robbit_testing import RosProcess

    started = []

    def start(package, executable, args=(), params=None, env=None):
        proc = RosProcess(package, executable, args, params, log_dir=tmp_path, env=env)
        started.append(proc)
        return proc

    yield start
    for proc in started:
        proc.stop()


@pytest.fixture
def test_node():
    from robbit_testing import TestNode

    node = TestNode()
    yield node
    node.close()
