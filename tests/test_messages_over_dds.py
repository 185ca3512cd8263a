"""Every robbit_msgs type crosses DDS between two OS processes with every field intact."""

import importlib
import os
import subprocess
import sys

import pytest
from rclpy.qos import QoSDurabilityPolicy, QoSProfile, QoSReliabilityPolicy

from robbit_common.testing import ROBBIT_MESSAGE_TYPES, filled_message

pytestmark = pytest.mark.ros

HERE = os.path.dirname(__file__)


def test_every_message_type_round_trips_between_processes(test_node, tmp_path):
    module = importlib.import_module('robbit_msgs.msg')
    qos = QoSProfile(
        depth=1,
        reliability=QoSReliabilityPolicy.RELIABLE,
        durability=QoSDurabilityPolicy.TRANSIENT_LOCAL,
    )
    received = {}
    subscriptions = []
    for type_name in ROBBIT_MESSAGE_TYPES:
        msg_class = getattr(module, type_name)
        subscriptions.append(
            test_node.node.create_subscription(
                msg_class,
                f'test/{type_name}',
                lambda msg, name=type_name: received.setdefault(name, msg),
                qos,
            )
        )
    log = open(tmp_path / 'publisher.log', 'wb')  # noqa: SIM115
    publisher = subprocess.Popen(
        [sys.executable, os.path.join(HERE, 'message_publisher.py')],
        stdout=log,
        stderr=subprocess.STDOUT,
        env={**os.environ, 'PYTHONPATH': HERE + os.pathsep + os.environ.get('PYTHONPATH', '')},
    )
    try:
        for sub in subscriptions:
            test_node.wait_for_publishers(sub)
        test_node.spin_until(
            lambda: len(received) == len(ROBBIT_MESSAGE_TYPES),
            timeout=15,
            what=f'one message of each type (got {sorted(received)})',
        )
    finally:
        publisher.terminate()
        publisher.wait(10)
        log.close()
    assert publisher.pid != os.getpid()
    for type_name in ROBBIT_MESSAGE_TYPES:
        expected = filled_message(getattr(module, type_name))
        got = received[type_name]
        for field in expected.get_fields_and_field_types():
            assert getattr(got, field) == getattr(expected, field), f'{type_name}.{field}'
        assert got == expected
