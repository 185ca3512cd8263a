"""The health of a run, from the counters its nodes report on /diagnostics: ROS-free, used by the
stack's summary and the benches.

Every node of the stack reports, every second and once more when it goes
(robbit_common.diagnostics), what it published and what its subscriptions delivered
(``published <topic>``, ``received <topic>``), the drivers their trips (``trips watchdog``,
``trips wall_watchdog``, ``trips stale_encoder``), the recorder what it wrote and lost
(``wrote <topic>``, ``recorder lost``), the control path the largest gap in its own scheduling
(``sched gap max [ms]``, robbit_common.sched_gap) and the sim its real-time slips (``slips``,
``slipped [ms]``). :meth:`NodeHealth.from_values` reads one node's report; :func:`run_health`
turns them, with the host's steal over the run (:func:`cpu_times`, /proc/stat), into the figures
of the run summary: samples that reached the controller, trips, recorder losses, and what says
whether a tripped run was the host's fault or the code's. Nothing here reads a log file: a run
whose logs could not be written (a full disk) reports the same figures.
"""

from __future__ import annotations

from dataclasses import dataclass, field

TRIPS = ('watchdog', 'stale_encoder', 'wall_watchdog')
CONTROL_PATH_GAPS = (
    'sim_node',
    'motor_driver',
    'brake_trigger',
    'epos2_emulator',
    'servo_emulator',
)
GAP_KEY = 'sched gap max [ms]'


@dataclass
class NodeHealth:
    """What one node's last report (its final one, if it went cleanly) says about the run."""

    published: dict[str, int] = field(default_factory=dict)
    received: dict[str, int] = field(default_factory=dict)
    trips: dict[str, int] = field(default_factory=lambda: dict.fromkeys(TRIPS, 0))
    lost: int | None = None  # recorder only
    wrote: dict[str, int] | None = None  # recorder only: messages per topic in the bag
    values: dict = field(default_factory=dict)  # the whole report
    final: bool = False  # the node's last report (sent as it went), not a periodic one

    @classmethod
    def from_values(cls, values: dict) -> NodeHealth:
        """From robbit_common.diagnostics.parse_array's entry of one node."""
        health = cls(values=dict(values), final=values.get('final') == 1)
        for key, value in values.items():
            kind, _, rest = key.partition(' ')
            if kind == 'published' and rest:
                health.published[rest] = int(value)
            elif kind == 'received' and rest:
                health.received[rest] = int(value)
            elif kind == 'trips' and rest:
                health.trips[rest] = int(value)
            elif kind == 'wrote' and rest:
                health.wrote = health.wrote or {}
                health.wrote[rest] = int(value)
        if 'recorder lost' in values:
            health.lost = int(values['recorder lost'])
            health.wrote = health.wrote or {}
        return health


def cpu_times(path: str = '/proc/stat') -> tuple[int, int] | None:
    """(steal, total) jiffies of all CPUs from /proc/stat (column 8 is the hypervisor's steal);
    None where the file is not there."""
    try:
        with open(path) as stat:
            fields = stat.readline().split()
    except OSError:
        return None
    if not fields or fields[0] != 'cpu':
        return None
    ticks = [int(v) for v in fields[1:9]]
    return ticks[7] if len(ticks) > 7 else 0, sum(ticks)


def steal_percent(before, after) -> float | None:
    """The host's steal between two cpu_times() readings [% of all CPU time]."""
    if before is None or after is None or after[1] <= before[1]:
        return None
    return 100.0 * (after[0] - before[0]) / (after[1] - before[1])


def run_health(
    nodes: dict[str, NodeHealth], namespace: str = '/robbit', host_steal: float | None = None
) -> dict:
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
    sim = nodes.get('sim_node')
    return {
        'host_steal': host_steal,
        'sched_gap_max_ms': {
            name: nodes[name].values[GAP_KEY]
            for name in CONTROL_PATH_GAPS
            if name in nodes and GAP_KEY in nodes[name].values
        },
        'slips': None if sim is None else sim.values.get('slips'),
        'slipped_ms': None if sim is None else sim.values.get('slipped [ms]'),
        'feedback_samples': feedback,
        'samples_at_controller': encoder,
        'controller_sample_ratio': reached,
        'watchdog_trips': sum(h.trips['watchdog'] for h in nodes.values()),
        'stale_encoder_trips': sum(h.trips['stale_encoder'] for h in nodes.values()),
        'wall_watchdog_trips': sum(h.trips['wall_watchdog'] for h in nodes.values()),
        'recorder_lost': None if recorder is None else recorder.lost,
        'unrecorded': unrecorded(nodes, namespace),
        'reports': sorted(name for name, h in nodes.items() if h.values),
    }


def unrecorded(nodes: dict[str, NodeHealth], namespace: str = '/robbit') -> int | None:
    """Messages the nodes said they published on recorded topics that the bag lacks: what
    the publishers' sequence numbers cannot show (the last messages of a best-effort stream).
    Over the nodes whose final report came (a killed node's last report is a second old: its
    counts would undercount); None without the recorder's own final count."""
    recorder = nodes.get('recorder')
    if recorder is None or recorder.wrote is None or not recorder.final:
        return None
    published: dict[str, int] = {}
    for name, health in nodes.items():
        if name == 'recorder' or not health.final:
            continue
        for topic, count in health.published.items():
            published[topic] = published.get(topic, 0) + count
    from robbit_common.topics import RECORDED_TOPICS

    recorded = {t if t.startswith('/') else f'{namespace}/{t}' for t in RECORDED_TOPICS}
    return sum(
        max(0, count - recorder.wrote.get(topic, 0))
        for topic, count in published.items()
        if topic in recorded
    )


def format_health(health: dict) -> str:
    parts = []
    if health.get('host_steal') is not None:
        parts.append(f'host steal {health["host_steal"]:.1f} %')
    gaps = health.get('sched_gap_max_ms') or {}
    if gaps:
        parts.append(
            'largest scheduling gap '
            + ', '.join(f'{name} {gap:.1f} ms' for name, gap in sorted(gaps.items()))
        )
    if health.get('slips') is not None:
        parts.append(
            f'sim slips {health["slips"]} ({health.get("slipped_ms") or 0.0:.1f} ms of sim time '
            'not caught up)'
        )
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
