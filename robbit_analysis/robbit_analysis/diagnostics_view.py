"""What the live view shows of the nodes' /diagnostics reports, ROS-free.

The reports come parsed (robbit_common.diagnostics.parse_array: node name -> its level, message
and values). Two views of them, both JSON for Foxglove:

- :func:`diagnostic_array` rebuilds the ``diagnostic_msgs/DiagnosticArray`` layout (header,
  status with level, name, message, hardware_id, values as key/value), which Foxglove's
  Diagnostics panels read, on the view's ``/diagnostics`` channel;
- :func:`graph_health` joins them into the run's health: per stream, what its publisher sent
  and what each receiving node (the recorder: what it wrote) got, as a fraction; the trips of
  every kind summed over the nodes; the recorder's losses; the sim's real-time factor; every
  node's publish rates. Shown on ``/robbit/view/health`` (Raw Message and Plot panels).
"""

from __future__ import annotations

_PUBLISHED, _RECEIVED, _WROTE, _RATE = 'published ', 'received ', 'wrote ', 'rate '
LEVEL_NAMES = {0: 'OK', 1: 'WARN', 2: 'ERROR', 3: 'STALE'}


def short_name(name: str) -> str:
    """'/robbit/sim_node' -> 'sim_node'."""
    return name.rstrip('/').rsplit('/', 1)[-1]


def diagnostic_array(reports: dict[str, dict], stamp_ns: int) -> dict:
    """The reports as a DiagnosticArray in JSON (Foxglove's Diagnostics panels)."""
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    status = []
    for name, entry in sorted(reports.items()):
        values = [
            {'key': str(k), 'value': str(v)}
            for k, v in entry.items()
            if k not in ('level', 'message', 'hardware_id')
        ]
        status.append(
            {
                'level': int(entry.get('level', 0)),
                'name': name,
                'message': str(entry.get('message', '')),
                'hardware_id': str(entry.get('hardware_id', '')),
                'values': values,
            }
        )
    return {'header': {'stamp': {'sec': sec, 'nsec': nsec}, 'frame_id': ''}, 'status': status}


def graph_health(reports: dict[str, dict]) -> dict:
    """The run's health from the nodes' latest reports (see the module docstring)."""
    published: dict[str, tuple[str, int]] = {}
    received: dict[str, dict[str, int]] = {}
    trips: dict[str, int] = {}
    rates: dict[str, float] = {}
    nodes = {}
    health: dict = {}
    for name, entry in sorted(reports.items()):
        node = short_name(name)
        nodes[node] = (
            LEVEL_NAMES.get(int(entry.get('level', 0)), '?') + ': ' + str(entry.get('message', ''))
        )
        for key, value in entry.items():
            if not isinstance(value, int | float) or isinstance(value, bool):
                continue
            if key.startswith(_PUBLISHED):
                published[key[len(_PUBLISHED) :]] = (node, value)
            elif key.startswith(_RECEIVED):
                received.setdefault(key[len(_RECEIVED) :], {})[node] = value
            elif key.startswith(_WROTE):
                received.setdefault(key[len(_WROTE) :], {})[node] = value
            elif key.startswith(_RATE):
                rates[f'{node} {key[len(_RATE) :]}'] = value
            elif key.startswith('trips '):
                trips[key[len('trips ') :]] = trips.get(key[len('trips ') :], 0) + value
        if node == 'sim_node' and 'real-time factor' in entry:
            health['real_time_factor'] = entry['real-time factor']
            health['sim_time'] = entry.get('sim time [s]')
            health['sim_paused'] = entry.get('paused') == 'yes'
        if node == 'recorder':
            health['recorder_lost'] = entry.get('recorder lost', 0)
            health['recorder_paused'] = entry.get('paused') == 'yes'
    streams = {}
    for topic, (publisher, sent) in sorted(published.items()):
        got = received.get(topic, {})
        if not got:
            continue
        streams[topic] = {
            'publisher': publisher,
            'sent': sent,
            'received': dict(sorted(got.items())),
            'delivered': {
                n: (round(v / sent, 6) if sent else None) for n, v in sorted(got.items())
            },
        }
    health.update({'nodes': nodes, 'trips': trips, 'streams': streams, 'rates': rates})
    return health
