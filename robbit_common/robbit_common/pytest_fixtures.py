"""The pytest fixtures and hooks of every Robbit test directory (installed, so that each package's
tests run on their own: ``cd robbit_sim && pytest test`` with the workspace sourced).

Loaded with ``-p robbit_common.pytest_fixtures`` (the repository's pytest.ini, each package's
setup.cfg).  Each pytest run takes a ROS_DOMAIN_ID of its own (an exclusive lock file per
id), so two runs on one machine never see each other's topics; discovery stays on this host.
"""

import os

import pytest

from robbit_common.testing import RosProcess, TestNode, claim_domain_id

_domain_lock = None


def pytest_configure(config):
    config.addinivalue_line(
        'markers',
        'ros: starts ROS 2 processes that talk over DDS (own ROS_DOMAIN_ID per test run)',
    )
    config.addinivalue_line('markers', 'slow: takes more than ~30 s')
    global _domain_lock
    _domain_lock = claim_domain_id(1, 100)  # held for the whole run, released at exit
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ.pop('ROS_LOCALHOST_ONLY', None)
    os.environ.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')


def pytest_report_header(config):
    return f'ROS_DOMAIN_ID={os.environ.get("ROS_DOMAIN_ID")} (claimed for this run)'


@pytest.fixture
def ros_processes(tmp_path):
    """Start node processes with `start(pkg, exe, ...)`; all are stopped after the test."""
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
    node = TestNode()
    yield node
    node.close()


@pytest.fixture
def make_node():
    """make(*ros_args, name=...): a RobbitNode on a context of its own, over real rcl."""
    import rclpy

    from robbit_common.params import RobbitNode

    made = []

    def make(*ros_args, name='probe'):
        context = rclpy.Context()
        rclpy.init(args=['probe', '--ros-args', *ros_args], context=context)
        node = RobbitNode(name, context=context)
        made.append((node, context))
        return node

    yield make
    for node, context in made:
        node.destroy_node()
        rclpy.shutdown(context=context)
