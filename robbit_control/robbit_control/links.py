"""Servo links: the seam between brake_trigger and the brake servo (docs/design.md §3).

brake_trigger commands the brake through :class:`ServoLink` only. ``topic``
(:class:`TopicServoLink`) publishes the servo pulse width on ``hw/servo/command`` to the sim
node (the emulated Arduino + servo); ``serial``
(:class:`robbit_control.serial_servo_link.SerialServoLink`) talks to the Arduino over its line
protocol (``robbit_protocols.servo_line``, host side ``robbit_control.servo_client``).

Pulse widths are device units [µs] (Parallax standard servo: 1000-2000 µs nominal, 750-2250 µs
absolute endpoints; docs/hardware.md).
"""

from __future__ import annotations

from collections.abc import Callable

from rclpy.node import Node

from robbit_common.qos import contract_qos
from robbit_control.seams import ServoLink
from robbit_msgs.msg import HwServoCommand
from robbit_protocols.servo_line import (  # noqa: F401  (the limits re-exported)
    PULSE_MAX_US,
    PULSE_MIN_US,
    checked_pulse_widths,
)


class TopicServoLink:
    """HwServoCommand on ``hw/servo/command`` (the contract's QoS: reliable; depth 1)."""

    def __init__(self, node: Node, engage_us: int, release_us: int) -> None:
        self._node = node
        self.set_pulse_widths(engage_us, release_us)
        self._msg = HwServoCommand()
        self._pub = node.create_publisher(
            HwServoCommand, 'hw/servo/command', contract_qos('hw/servo/command', 1)
        )

    def set_pulse_widths(self, engage_us: int, release_us: int) -> None:
        self.engage_us, self.release_us = checked_pulse_widths(engage_us, release_us)

    def command(self, engage: bool, stamp=None) -> None:
        msg = self._msg
        msg.header.stamp = stamp if stamp is not None else self._node.get_clock().now().to_msg()
        msg.pulse_us = self.engage_us if engage else self.release_us
        self._pub.publish(msg)

    def close(self) -> None:
        pass


def _serial_link(node: Node, engage_us: int, release_us: int, **options) -> ServoLink:
    from robbit_control.serial_servo_link import SerialServoLink  # pyserial only when used

    return SerialServoLink(node, engage_us, release_us, **options)


# Link name (the ``servo_link`` parameter) -> factory(node, engage_us, release_us, **options).
SERVO_LINKS: dict[str, Callable[..., ServoLink]] = {
    'topic': TopicServoLink,
    'serial': _serial_link,
}

# Parameters each link declares when it is selected (a test checks them against the
# declarations); brake_trigger accepts the others' names unused, since one YAML lists them all.
SERVO_LINK_PARAMETERS: dict[str, tuple[str, ...]] = {
    'topic': (),
    'serial': (
        'servo_port',
        'servo_baud',
        'servo_reply_timeout',
        'servo_retries',
        'servo_ready_timeout',
        'servo_reopen_period',
    ),
}


def unused_parameters(table: dict[str, tuple[str, ...]], selected: str) -> set[str]:
    """The parameter names of every entry of ``table`` but ``selected``."""
    return {name for kind, names in table.items() if kind != selected for name in names}


def make_servo_link(
    kind: str, node: Node, engage_us: int, release_us: int, **options
) -> ServoLink:
    try:
        factory = SERVO_LINKS[kind]
    except KeyError:
        raise ValueError(
            f"unknown servo link '{kind}' (known: {', '.join(SERVO_LINKS)})"
        ) from None
    return factory(node, engage_us, release_us, **options)
