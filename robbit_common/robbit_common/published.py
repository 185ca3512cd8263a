"""Count what a node publishes and receives, per topic, and say it when the node goes.

The recorder logs what it wrote per topic; every node of the stack logs what it sent
(`published: /robbit/encoder 10021, ...`) and what its subscriptions delivered (`received:
/robbit/hw/motor/feedback 10030, ...`), so a bag can be checked against its publishers
(tests/test_recording.py) and the stack can say how many samples reached each node (its run
summary). A mixin for rclpy nodes: `class SimNode(CountedPublishers, Node)`. A node that takes
messages itself (robbit_common.polled) counts them with `count_received`.
"""

from __future__ import annotations

from collections import Counter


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

    def destroy_node(self):
        self.get_logger().info(self.published_summary())
        self.get_logger().info(self.received_summary())
        return super().destroy_node()
