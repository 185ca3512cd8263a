"""Subscriptions whose messages the node takes itself, in batches, instead of one dispatch each.

An executor dispatch costs a subscriber 50-150 µs of CPU per message (rclpy's EventsExecutor /
SingleThreadedExecutor, measured on the 2-core host), a direct take a few µs. A node that does
not have to react to each message at once (the recorder, the simulated mocap at its camera
rate, the stack's monitor) puts its high-rate subscriptions in a :class:`PolledGroup`, which no
executor dispatches, and takes what has queued every few ms with :func:`take_all`. The
subscription's history depth must hold what arrives between two takes.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import ExitStack

from rclpy.callback_groups import CallbackGroup
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

# The 1 kHz sample streams (hw/motor/feedback, encoder) as their readers take them: best effort
# like rclpy's sensor-data profile, but a history of 100 ms instead of 5 samples, so a reader
# that the host did not schedule for a few ms still gets every sample, in order.
SAMPLE_READER_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.BEST_EFFORT
)


class PolledGroup(CallbackGroup):
    """A callback group no executor dispatches (they leave its entities out of the wait set).

    Honoured by rclpy's Python executors (SingleThreaded, MultiThreaded). The C++
    EventsExecutor ignores callback groups: a node with polled subscriptions must not be
    spun by it.
    """

    def can_execute(self, entity) -> bool:
        return False

    def beginning_execution(self, entity) -> bool:
        return False

    def ending_execution(self, entity) -> None:
        pass


def never_dispatched(*_args) -> None:  # pragma: no cover - the callback of a polled entity
    """The callback to give a subscription in a PolledGroup: it is never called."""
    raise AssertionError('a polled subscription is taken directly, never dispatched')


def take_all(subscription, limit: int = 100_000, raw: bool = False) -> Iterator:
    """Yield what is queued on ``subscription`` now, oldest first (``limit`` at most).

    Each item is the message (deserialized, or CDR bytes for a raw subscription) and, with
    ``raw=True``, a ``(data, info)`` pair: rmw's message info (timestamps, sequence number).
    """
    handle, msg_type, want_raw = subscription.handle, subscription.msg_type, subscription.raw
    for _ in range(limit):
        with handle:
            taken = handle.take_message(msg_type, want_raw)
        if taken is None:
            return
        yield taken if raw else taken[0]


class MessageWait:
    """Block until one of a few subscriptions has a message (or a timeout): a wait set of
    just those, a few µs, where an executor pass over every entity of a node (parameter
    services included) costs a few hundred µs. Take the messages with :func:`take_all`.

    Uses rclpy's wait-set binding (what its executors are built on).
    """

    def __init__(self, node, subscriptions) -> None:
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

        self._context = node.context
        self._subscriptions = tuple(subscriptions)
        self._wait_set = _rclpy.WaitSet(
            len(self._subscriptions), 0, 0, 0, 0, 0, node.context.handle
        )

    def wait(self, timeout: float) -> bool:
        """Wait up to ``timeout`` s of wall time; True when a message is ready."""
        with ExitStack() as stack:
            stack.enter_context(self._context.handle)
            wait_set = self._wait_set
            wait_set.clear_entities()
            for subscription in self._subscriptions:
                stack.enter_context(subscription.handle)
                wait_set.add_subscription(subscription.handle)
            wait_set.wait(max(0, int(timeout * 1e9)))
            return bool(wait_set.get_ready_entities('subscription'))


def spin_polled(node, poll_period: float, poll, stop, service_period: float = 0.05) -> None:
    """The loop of a node whose streams are polled: every ``poll_period`` s of wall time
    ``poll()`` takes what has queued; every ``service_period`` s one executor pass serves
    timers, services and parameters. Until ``stop()`` is true or the context shuts down.

    A Python executor: it honours the PolledGroup (the C++ EventsExecutor does not).
    """
    import time

    from rclpy.executors import SingleThreadedExecutor

    executor = SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    next_service = 0.0
    while node.context.ok() and not stop():
        time.sleep(poll_period)
        poll()
        now = time.monotonic()
        if now >= next_service:
            next_service = now + service_period
            executor.spin_once(timeout_sec=0.0)
