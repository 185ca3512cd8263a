"""Motor transports: the seam between motor_driver and the motor controller (docs/design.md §3).

motor_driver talks to the motor only through :class:`MotorTransport`: it hands over a current
setpoint in device units and gets feedback samples back through the callback it registered.
``topic`` (:class:`TopicMotorTransport`) exchanges ``hw/motor/command`` / ``hw/motor/feedback``
with the sim node; ``epos2`` (:class:`robbit_control.epos2_transport.Epos2Transport`) runs the
EPOS2 serial protocol (``robbit_control.epos2``) on a port.

Threading contract: ``on_feedback`` may be called from the executor (topic) or from a poll
thread (serial); the node must not assume either.
"""

from __future__ import annotations

from collections.abc import Callable

from rclpy.duration import Duration
from rclpy.node import Node

from robbit_common.polled import SAMPLE_READER_QOS
from robbit_common.qos import contract_qos
from robbit_control.seams import MotorFeedback, MotorTransport, RateMeter
from robbit_msgs.msg import HwMotorCommand, HwMotorFeedback

# The contract's QoS (reliable); the writer keeps 100 samples until every reader acked them, so
# a reader that takes in batches (the recorder) gets every command even at 1 kHz (lockstep).
COMMAND_QOS = contract_qos('hw/motor/command', 100)


class TopicMotorTransport:
    """``hw/motor/command`` out (reliable, depth 1), ``hw/motor/feedback`` in (sensor data)."""

    def __init__(self, node: Node, on_feedback: Callable[[MotorFeedback], None]) -> None:
        self._node = node
        self._on_feedback = on_feedback
        self._rate = RateMeter()
        self._msg = HwMotorCommand()
        self._pub = node.create_publisher(HwMotorCommand, 'hw/motor/command', COMMAND_QOS)
        self._sub = node.create_subscription(
            HwMotorFeedback, 'hw/motor/feedback', self._feedback, SAMPLE_READER_QOS
        )

    def _feedback(self, msg: HwMotorFeedback) -> None:
        self._rate.tick()
        self._on_feedback(
            MotorFeedback(
                msg.position_counts,
                msg.velocity_rpm,
                msg.current_ma,
                msg.statusword,
                msg.header.stamp,
            )
        )

    def send(self, current_ma: int, stamp=None) -> None:
        msg = self._msg
        msg.header.stamp = stamp if stamp is not None else self._node.get_clock().now().to_msg()
        msg.current_ma = int(current_ma)
        self._pub.publish(msg)

    @property
    def cycle_rate(self) -> float:
        return self._rate.rate

    @property
    def fault(self) -> str:
        return ''

    def close(self, timeout: float = 0.5) -> None:
        """Zero current, waiting (up to ``timeout`` s wall) until the subscribers acked it."""
        from robbit_control.driver_main import stamp_after

        self.send(0, stamp_after(self._node.get_clock().now().to_msg(), self._msg.header.stamp))
        self._pub.wait_for_all_acked(Duration(seconds=timeout))


def _epos2_transport(node: Node, on_feedback, **options) -> MotorTransport:
    from robbit_control.epos2_transport import Epos2Transport  # pyserial only when used

    return Epos2Transport(node, on_feedback, **options)


# Transport name (the ``transport`` parameter) -> factory(node, on_feedback, **options).
MOTOR_TRANSPORTS: dict[str, Callable[..., MotorTransport]] = {
    'topic': TopicMotorTransport,
    'epos2': _epos2_transport,
}

# Parameters each transport declares when it is selected (a test checks them against the
# declarations); motor_driver accepts the others' names unused, since one YAML lists them all.
MOTOR_TRANSPORT_PARAMETERS: dict[str, tuple[str, ...]] = {
    'topic': (),
    'epos2': (
        'port',
        'baud',
        'node_id',
        'framing',
        'poll_rate',
        'timeout',
        'retries',
        'resync_delay',
        'recovery_period',
    ),
}


def make_motor_transport(kind: str, node: Node, on_feedback, **options) -> MotorTransport:
    try:
        factory = MOTOR_TRANSPORTS[kind]
    except KeyError:
        raise ValueError(
            f"unknown motor transport '{kind}' (known: {', '.join(MOTOR_TRANSPORTS)})"
        ) from None
    return factory(node, on_feedback, **options)
