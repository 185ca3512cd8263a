"""Count what a node publishes, per topic, and say it when the node goes.

The recorder logs what it wrote per topic; every node of the stack logs what it sent
(`published: /robbit/encoder 10021, ...`), so a bag can be checked against its publishers
(tests/test_recording.py). A mixin for rclpy nodes: `class SimNode(CountedPublishers, Node)`.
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

    def published_summary(self) -> str:
        counts = getattr(self, 'published_counts', Counter())
        return 'published: ' + ', '.join(f'{t} {n}' for t, n in sorted(counts.items()))

    def destroy_node(self):
        self.get_logger().info(self.published_summary())
        return super().destroy_node()
