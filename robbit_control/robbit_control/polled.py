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

from rclpy.callback_groups import CallbackGroup


class PolledGroup(CallbackGroup):
    """A callback group no executor dispatches (they leave its entities out of the wait set)."""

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
