"""Count what a node publishes and receives, per topic, report it on /diagnostics and say it
when the node goes.

Every node of the stack counts what it sent and what its subscriptions delivered, reports the
counts with its other counters on /diagnostics (`start_diagnostics`, robbit_common.diagnostics:
`published /robbit/encoder: 10021`, `received /robbit/hw/motor/feedback: 10030`, every second
and once more as it goes), and logs them when it goes (`published: /robbit/encoder 10021,
...`), so a bag can be checked against its publishers (tests/test_recording.py) and the stack
can say how many samples reached each node (its run summary, from the reports, not the logs).
A mixin for rclpy nodes: `class SimNode(CountedPublishers, Node)`. A node that takes messages
itself (robbit_common.polled) counts them with `count_received`.
"""

from __future__ import annotations

from collections import Counter

FINAL_REPORT_WAIT = 0.3  # [s, wall] the most a node waits for its last report to be acknowledged


class PublishRates:
    """{'rate <topic> [Hz]': messages per wall second since the last report} of the topics a
    node publishes: a value source of its /diagnostics report (the rates rqt shows)."""

    def __init__(self, node, now=None) -> None:
        import time

        self._node, self._now = node, now or time.monotonic
        self._last: tuple[float, dict] | None = None

    def __call__(self) -> dict:
        now = self._now()
        counts = dict(getattr(self._node, 'published_counts', {}))
        last, self._last = self._last, (now, counts)
        if last is None or now <= last[0]:
            return {}
        dt = now - last[0]
        return {
            f'rate {t} [Hz]': round((n - last[1].get(t, 0)) / dt, 2)
            for t, n in sorted(counts.items())
        }


class CountedPublishers:
    """Every publisher made by create_publisher counts its messages; destroy_node logs them."""

    def create_publisher(self, *args, **kwargs):
        publisher = super().create_publisher(*args, **kwargs)
        if not hasattr(self, 'published_counts'):
            self.published_counts = Counter()
        publish, topic, counts = publisher.publish, publisher.topic_name, self.published_counts

        def counted_publish(msg):
            publish(msg)
            counts[topic] += 1

        publisher.publish = counted_publish
        return publisher

    def create_subscription(self, msg_type, topic, callback, *args, **kwargs):
        if not hasattr(self, 'received_counts'):
            self.received_counts = Counter()
        counts = self.received_counts
        subscription = None

        def counted_callback(*cb_args):
            counts[subscription.topic_name] += 1
            return callback(*cb_args)

        subscription = super().create_subscription(
            msg_type, topic, counted_callback, *args, **kwargs
        )
        return subscription

    def count_received(self, topic: str, n: int = 1) -> None:
        """Count ``n`` messages a node took itself from ``topic``."""
        if not hasattr(self, 'received_counts'):
            self.received_counts = Counter()
        self.received_counts[topic] += n

    def received_summary(self) -> str:
        counts = getattr(self, 'received_counts', Counter())
        return 'received: ' + ', '.join(f'{t} {n}' for t, n in sorted(counts.items()) if n)

    def published_summary(self) -> str:
        counts = getattr(self, 'published_counts', Counter())
        return 'published: ' + ', '.join(f'{t} {n}' for t, n in sorted(counts.items()))

    def counters(self) -> dict[str, int]:
        """{'published <topic>': n, 'received <topic>': n} for the node's diagnostics."""
        out = {
            f'published {t}': n for t, n in sorted(getattr(self, 'published_counts', {}).items())
        }
        for topic, n in sorted(getattr(self, 'received_counts', {}).items()):
            out[f'received {topic}'] = n
        return out

    def start_diagnostics(self, period: float = 1.0):
        """The node's /diagnostics report (robbit_common.diagnostics.NodeDiagnostics) with its
        counters in it; the node adds its own values to the returned object. Its final report
        goes out in destroy_node."""
        from robbit_common.diagnostics import NodeDiagnostics

        self.diagnostics = NodeDiagnostics(self, period=period)
        self.diagnostics.add_values(self.counters)
        self.diagnostics.add_values(PublishRates(self))
        return self.diagnostics

    def destroy_node(self):
        diagnostics = getattr(self, 'diagnostics', None)
        if diagnostics is not None:
            from robbit_common.supervision import supervisor_gone

            # the last counters, acknowledged by the readers (the stack's monitor) before we
            # go; with the stack dead there is nobody to wait for
            wait = 0.0 if supervisor_gone() else FINAL_REPORT_WAIT
            diagnostics.publish(wait=wait, final=True)
        self.get_logger().info(self.published_summary())
        self.get_logger().info(self.received_summary())
        return super().destroy_node()
