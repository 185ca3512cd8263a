"""Publish one filled instance of every robbit_msgs type, each on its own topic, until stopped.

Run as a separate process by test_messages_over_dds.py (the other end of the DDS link).
"""

import importlib
import sys

import rclpy
from rclpy.qos import QoSDurabilityPolicy, QoSProfile, QoSReliabilityPolicy

from robbit_common.testing import ROBBIT_MESSAGE_TYPES, filled_message, spin_until_stopped


def main():
    rclpy.init()
    node = rclpy.create_node('message_publisher', namespace='/robbit')
    qos = QoSProfile(
        depth=1,
        reliability=QoSReliabilityPolicy.RELIABLE,
        durability=QoSDurabilityPolicy.TRANSIENT_LOCAL,
    )
    module = importlib.import_module('robbit_msgs.msg')
    publishers = []
    for type_name in ROBBIT_MESSAGE_TYPES:
        msg_class = getattr(module, type_name)
        pub = node.create_publisher(msg_class, f'test/{type_name}', qos)
        publishers.append((pub, filled_message(msg_class)))

    def publish_all():
        for pub, msg in publishers:
            pub.publish(msg)

    node.create_timer(0.1, publish_all)
    spin_until_stopped(node)


if __name__ == '__main__':
    sys.exit(main())
