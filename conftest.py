"""Test-run set-up shared by every test directory.

Each pytest run takes a ROS_DOMAIN_ID of its own (an exclusive lock file per id), so two runs
on one machine never see each other's topics; discovery stays on this host.
"""

import os

import pytest


def pytest_configure(config):
    from robbit_testing import claim_domain_id

    os.environ['ROS_DOMAIN_ID'] = str(claim_domain_id())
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
