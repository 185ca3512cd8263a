"""What ``robbit-bag info`` says about a bag (one MCAP file or a bag directory), ROS-free.

Read from each file's summary section (statistics, channels, schemas, chunk indexes: no message
is decoded), like ``ros2 bag info``; a file without a footer (a recorder killed mid-run) is
scanned record by record instead and marked truncated. Beyond rosbag2's figures it gives each
topic's offered QoS, the chunk compression, and the recorder's own figures from its
``robbit_recorder`` record: messages lost (publisher sequence gaps), left out while paused,
written with a replaced stamp, and not written.
"""

from __future__ import annotations

import datetime
import json
import pathlib

from mcap.reader import make_reader
from mcap.records import Channel, Message, Metadata, Schema

from robbit_bag.bag import files_of
from robbit_bag.layout import METADATA_FILE, LayoutError, read_metadata
from robbit_bag.reader import DAMAGE_ERRORS, BagError, has_footer, iter_complete_records
from robbit_bag.writer import parse_qos_profiles

RECORDER_RECORD = 'robbit_recorder'


def _file_info(path: pathlib.Path) -> dict:
    """Per-file figures: times, per-topic counts and metadata, compression, records."""
    out = {
        'path': path,
        'size': path.stat().st_size,
        'truncated': not has_footer(path),
        'topics': {},
        'compression': set(),
        'metadata': {},
        'start_ns': None,
        'end_ns': None,
    }
    topics = out['topics']

    def topic(channel: Channel, schema: Schema | None) -> dict:
        entry = topics.get(channel.topic)
        if entry is None:
            entry = topics[channel.topic] = {
                'type': schema.name if schema else '',
                'count': 0,
                'serialization_format': channel.message_encoding,
                'offered_qos_profiles': parse_qos_profiles(
                    channel.metadata.get('offered_qos_profiles', '')
                ),
                'type_hash': channel.metadata.get('topic_type_hash', ''),
            }
        return entry

    if not out['truncated']:
        try:
            with open(path, 'rb') as f:
                reader = make_reader(f)
                summary = reader.get_summary()
                if summary is None:
                    raise BagError(f'{path}: no summary section')
                counts = summary.statistics.channel_message_counts if summary.statistics else {}
                for channel in summary.channels.values():
                    entry = topic(channel, summary.schemas.get(channel.schema_id))
                    entry['count'] += counts.get(channel.id, 0)
                if summary.statistics and summary.statistics.message_count:
                    out['start_ns'] = summary.statistics.message_start_time
                    out['end_ns'] = summary.statistics.message_end_time
                out['compression'] = {c.compression or 'none' for c in summary.chunk_indexes}
                out['metadata'] = {r.name: dict(r.metadata) for r in reader.iter_metadata()}
            return out
        except DAMAGE_ERRORS as error:
            raise BagError(
                f'{path}: damaged MCAP ({type(error).__name__}: {error}); try robbit-bag recover'
            ) from None
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    with open(path, 'rb') as f:
        for record, _end in iter_complete_records(f):
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                channels[record.id] = record
            elif isinstance(record, Message) and record.channel_id in channels:
                channel = channels[record.channel_id]
                topic(channel, schemas.get(channel.schema_id))['count'] += 1
                t = record.log_time
                out['start_ns'] = t if out['start_ns'] is None else min(out['start_ns'], t)
                out['end_ns'] = t if out['end_ns'] is None else max(out['end_ns'], t)
            elif isinstance(record, Metadata):
                out['metadata'][record.name] = dict(record.metadata)
    return out


def bag_info(path) -> dict:
    """Every figure of ``robbit-bag info`` as plain data (what ``--json`` prints)."""
    path = pathlib.Path(path)
    files = [_file_info(f) for f in files_of(path)]
    topics: dict[str, dict] = {}
    metadata: dict[str, dict] = {}
    for info in files:
        metadata.update(info['metadata'])
        for name, entry in info['topics'].items():
            total = topics.setdefault(name, {**entry, 'count': 0})
            total['count'] += entry['count']
    starts = [f['start_ns'] for f in files if f['start_ns'] is not None]
    ends = [f['end_ns'] for f in files if f['end_ns'] is not None]
    start, end = (min(starts), max(ends)) if starts else (0, 0)
    directory = path.is_dir()
    yaml_state = None
    if directory:
        yaml_state = 'missing'
        if (path / METADATA_FILE).is_file():
            try:
                listed = read_metadata(path)
                yaml_state = (
                    'matches the files'
                    if listed.get('message_count') == sum(t['count'] for t in topics.values())
                    and listed.get('relative_file_paths') == [f['path'].name for f in files]
                    else 'out of date (robbit-bag reindex rebuilds it)'
                )
            except LayoutError:
                yaml_state = 'unreadable (robbit-bag reindex rebuilds it)'
    recorder = metadata.get(RECORDER_RECORD, {})
    robbit = metadata.get('robbit', {})
    return {
        'path': str(path),
        'files': [
            {
                'path': f['path'].name if directory else str(f['path']),
                'size': f['size'],
                'messages': sum(t['count'] for t in f['topics'].values()),
                'start_ns': f['start_ns'],
                'end_ns': f['end_ns'],
                'truncated': f['truncated'],
            }
            for f in files
        ],
        'metadata_yaml': yaml_state,
        'size': sum(f['size'] for f in files),
        'storage_id': 'mcap',
        'ros_distro': 'jazzy',
        'compression': sorted(set().union(*(f['compression'] for f in files))),
        'start_ns': start,
        'end_ns': end,
        'duration_ns': end - start,
        'messages': sum(t['count'] for t in topics.values()),
        'topics': {
            name: {
                'type': t['type'],
                'count': t['count'],
                'serialization_format': t['serialization_format'],
                'qos': _qos_summary(t['offered_qos_profiles']),
                'publishers': len(t['offered_qos_profiles']),
                'type_hash': t['type_hash'],
            }
            for name, t in sorted(topics.items())
        },
        'truncated': [f['path'].name for f in files if f['truncated']],
        'recorder': _recorder_figures(recorder),
        'run': {k: robbit[k] for k in ('run_name', 'started_utc', 'git_commit') if k in robbit},
    }


def _qos_summary(profiles: list[dict]) -> str:
    """'reliable/volatile' of the offers ('mixed: ...' when publishers differ, '' if none)."""
    kinds = sorted({f'{p.get("reliability")}/{p.get("durability")}' for p in profiles})
    if not kinds:
        return ''
    return kinds[0] if len(kinds) == 1 else 'mixed: ' + ', '.join(kinds)


def _recorder_figures(record: dict) -> dict | None:
    """The recorder's health record: losses per topic and the totals (None if absent)."""
    if not record:
        return None
    try:
        lost = json.loads(record.get('lost_messages', '{}'))
    except ValueError:
        lost = {}

    def number(key):
        try:
            return int(record.get(key, 0))
        except ValueError:
            return 0

    return {
        'lost_total': number('lost_total'),
        'lost_messages': lost,
        'paused_messages': number('paused_messages'),
        'unstampable_messages': number('unstampable_messages'),
        'write_errors': number('write_errors'),
        'splits': number('splits'),
        'snapshots': number('snapshots'),
    }


def _size(n: int) -> str:
    size, units = float(n), ['B', 'KiB', 'MiB', 'GiB', 'TiB']
    index = 0
    while size >= 1024 and index < 4:
        size /= 1024
        index += 1
    return f'{size:.0f} {units[index]}' if index == 0 else f'{size:.1f} {units[index]}'


def _time(ns: int) -> str:
    """rosbag2's layout: 'Jan  1 1970 00:00:10.000000000 (10.000000000)' (local time)."""
    sec, nsec = divmod(ns, 1_000_000_000)
    moment = datetime.datetime.fromtimestamp(sec)
    return (
        f'{moment.strftime("%b")} {moment.day:2d} {moment.year} '
        f'{moment.strftime("%H:%M:%S")}.{nsec:09d} ({sec}.{nsec:09d})'
    )


def format_info(info: dict) -> str:
    """The figures in ``ros2 bag info``'s layout, then the QoS and the recorder's figures."""
    lines = []

    def field(label: str, values: list[str]) -> None:
        head = f'{label + ":":<19}'
        lines.append(head + (values[0] if values else ''))
        lines.extend(' ' * 19 + v for v in values[1:])

    field('Files', [f['path'] + (' (truncated)' if f['truncated'] else '') for f in info['files']])
    field('Bag size', [_size(info['size'])])
    field('Storage id', [info['storage_id']])
    field('ROS Distro', [info['ros_distro']])
    field('Duration', [f'{info["duration_ns"] / 1e9:.9f}s'])
    field('Start', [_time(info['start_ns'])])
    field('End', [_time(info['end_ns'])])
    field('Messages', [str(info['messages'])])
    field(
        'Topic information',
        [
            f'Topic: {name} | Type: {t["type"]} | Count: {t["count"]} | '
            f'Serialization Format: {t["serialization_format"]}'
            for name, t in info['topics'].items()
        ],
    )
    field(
        'QoS offered',
        [
            f'{name}: {t["qos"] or "unknown"} ({t["publishers"]} publisher(s))'
            for name, t in info['topics'].items()
        ],
    )
    field('Compression', [', '.join(info['compression']) or 'none (no chunks)'])
    if len(info['files']) > 1 or info['metadata_yaml'] is not None:
        per_file = [
            f'{f["path"]}: {f["messages"]} messages, '
            + (
                f'{(f["end_ns"] - f["start_ns"]) / 1e9:.3f} s from {f["start_ns"] / 1e9:.3f} s'
                if f['start_ns'] is not None
                else 'empty'
            )
            + f', {_size(f["size"])}'
            for f in info['files']
        ]
        field('Splits', per_file)
        field('metadata.yaml', [info['metadata_yaml']])
    recorder = info['recorder']
    if recorder is None:
        field('Recorder', ['no robbit_recorder record (not finished by the robbit recorder)'])
    else:
        lost = recorder['lost_messages']
        field(
            'Recorder losses',
            [
                f'{recorder["lost_total"]} messages (publisher sequence gaps)'
                + (': ' + ', '.join(f'{t} {n}' for t, n in sorted(lost.items())) if lost else ''),
                f'{recorder["paused_messages"]} left out while paused, '
                f'{recorder["write_errors"]} not written, '
                f'{recorder["unstampable_messages"]} with a replaced stamp',
            ],
        )
    if info['truncated']:
        field(
            'Truncated',
            [
                f'{", ".join(info["truncated"])}: no footer (the recorder was killed); the counts '
                'are of every complete record; robbit-bag recover rewrites it'
            ],
        )
    return '\n'.join(lines)
