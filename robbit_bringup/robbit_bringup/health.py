"""The health of a run, read from what its nodes log: ROS-free, used by the stack's summary.

Every node of the stack logs on shutdown what it published and what its subscriptions
delivered (robbit_common.published), the drivers log each watchdog / stale-encoder trip as an
ERROR, and the recorder logs the messages it lost (gaps in the publishers' sequence numbers).
`NodeHealth.feed(line)` collects those from one node's output; `run_health` turns them into
the figures of the run summary: samples that reached the controller, trips, recorder losses.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import re

_COUNTS = re.compile(r'\]: (published|received): (.*)$')
_LOST = re.compile(r'\]: lost (\d+) messages')
_WROTE = re.compile(r'\]: wrote \d+ messages to .*?: (.*)$')
TRIP_PATTERNS = {
    'watchdog': re.compile(r'\[ERROR\].*watchdog: no torque setpoint'),
    'stale_encoder': re.compile(r'\[ERROR\].*encoder stale'),
    'wall_watchdog': re.compile(r'\[ERROR\].*wall-time watchdog'),
}


def parse_counts(text: str) -> dict[str, int]:
    """'/robbit/encoder 10021, /clock 300' -> {'/robbit/encoder': 10021, '/clock': 300}."""
    counts = {}
    for item in text.split(', '):
        topic, _, number = item.strip().rpartition(' ')
        if topic and number.isdigit():
            counts[topic] = int(number)
    return counts


@dataclass
class NodeHealth:
    """What one node's log says about the run."""

    published: dict[str, int] = field(default_factory=dict)
    received: dict[str, int] = field(default_factory=dict)
    trips: dict[str, int] = field(default_factory=lambda: dict.fromkeys(TRIP_PATTERNS, 0))
    lost: int | None = None  # recorder only
    wrote: dict[str, int] | None = None  # recorder only: messages per topic in the bag

    def feed(self, line: str) -> None:
        match = _COUNTS.search(line)
        if match:
            target = self.published if match.group(1) == 'published' else self.received
            target.update(parse_counts(match.group(2)))
            return
        for kind, pattern in TRIP_PATTERNS.items():
            if pattern.search(line):
                self.trips[kind] += 1
                return
        match = _LOST.search(line)
        if match:
            self.lost = int(match.group(1))
            return
        match = _WROTE.search(line)
        if match:
            self.wrote = parse_counts(match.group(1))


def run_health(nodes: dict[str, NodeHealth], namespace: str = '/robbit') -> dict:
    """The summary's health figures from every node's NodeHealth (missing nodes: None)."""

    def get(node, kind, topic):
        health = nodes.get(node)
        if health is None:
            return None
        return getattr(health, kind).get(f'{namespace}/{topic}')

    feedback = get('sim_node', 'published', 'hw/motor/feedback')
    encoder = get('brake_trigger', 'received', 'encoder')
    reached = None
    if feedback and encoder is not None:
        reached = encoder / feedback
    recorder = nodes.get('recorder')
    return {
        'feedback_samples': feedback,
        'samples_at_controller': encoder,
        'controller_sample_ratio': reached,
        'watchdog_trips': sum(h.trips['watchdog'] for h in nodes.values()),
        'stale_encoder_trips': sum(h.trips['stale_encoder'] for h in nodes.values()),
        'wall_watchdog_trips': sum(h.trips['wall_watchdog'] for h in nodes.values()),
        'recorder_lost': None if recorder is None else recorder.lost,
        'unrecorded': unrecorded(nodes, namespace),
    }


def unrecorded(nodes: dict[str, NodeHealth], namespace: str = '/robbit') -> int | None:
    """Messages the nodes said they published on recorded topics that the bag lacks: what
    the publishers' sequence numbers cannot show (the last messages of a best-effort stream).
    Over the nodes that logged their counts (a killed one does not); None without the
    recorder's own count."""
    recorder = nodes.get('recorder')
    if recorder is None or recorder.wrote is None:
        return None
    published: dict[str, int] = {}
    for name, health in nodes.items():
        if name == 'recorder':
            continue
        if not health.published:
            continue  # a node that did not say (killed): its topics are unknown
        for topic, count in health.published.items():
            published[topic] = published.get(topic, 0) + count
    from robbit_bringup.graph import RECORDED_TOPICS

    recorded = {t if t.startswith('/') else f'{namespace}/{t}' for t in RECORDED_TOPICS}
    return sum(
        max(0, count - recorder.wrote.get(topic, 0))
        for topic, count in published.items()
        if topic in recorded
    )


def format_health(health: dict) -> str:
    parts = []
    if health['controller_sample_ratio'] is not None:
        parts.append(
            f'{health["samples_at_controller"]}/{health["feedback_samples"]} feedback samples '
            f'reached brake_trigger ({100.0 * health["controller_sample_ratio"]:.2f} %)'
        )
    parts.append(f'watchdog trips {health["watchdog_trips"]}')
    parts.append(f'encoder-timeout trips {health["stale_encoder_trips"]}')
    if health.get('wall_watchdog_trips'):
        parts.append(f'wall-time watchdog trips {health["wall_watchdog_trips"]}')
    if health['recorder_lost'] is not None:
        parts.append(f'recorder lost {health["recorder_lost"]} messages')
    if health.get('unrecorded'):
        parts.append(f'{health["unrecorded"]} published messages not in the bag')
    return '  health: ' + ', '.join(parts)
