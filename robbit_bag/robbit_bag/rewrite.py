"""Bags rewritten: topics and a time window picked (``filter``), recompressed, merged and split
(``convert``), ``metadata.yaml`` rebuilt (``reindex``), truncated files made whole (``recover``).
ROS-free; what ``robbit-bag`` runs (robbit_bag.cli).

Messages are copied as they are (CDR bytes, log time, publish time, sequence), with each
topic's schema text, offered QoS and type hash from its input channel, so the output is a bag of
the same conventions (robbit_bag.writer) that rosbags and ``ros2 bag`` open.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
import heapq
import json
import pathlib
import re

from mcap.reader import make_reader

from robbit_bag.bag import files_of
from robbit_bag.layout import (
    LayoutError,
    bag_files,
    directory_metadata,
    split_directory,
    write_metadata,
)
from robbit_bag.reader import (
    DAMAGE_ERRORS,
    BagError,
    check_mcap,
    describe_salvage,
    has_footer,
    salvage_file,
)
from robbit_bag.split_writer import SplitBagWriter
from robbit_bag.writer import McapBagWriter, parse_qos_profiles


def topic_selector(
    topics: Iterable[str] = (),
    exclude_topics: Iterable[str] = (),
    regex: str = '',
    exclude_regex: str = '',
) -> Callable[[str], bool]:
    """Whether a topic is kept: named in ``topics`` (absolute or a relative tail) or matching
    ``regex`` (re.search, as rosbag2's ``-e``), everything when neither is given; then minus
    ``exclude_topics`` and what matches ``exclude_regex``."""
    topics, exclude_topics = list(topics), list(exclude_topics)
    try:
        include = re.compile(regex) if regex else None
        exclude = re.compile(exclude_regex) if exclude_regex else None
    except re.error as error:
        raise ValueError(f'bad regular expression: {error}') from None

    def named(name: str, names: list[str]) -> bool:
        return any(name == t or name.endswith('/' + t.lstrip('/')) for t in names)

    def keep(name: str) -> bool:
        chosen = named(name, topics) or (include is not None and include.search(name))
        if (topics or include is not None) and not chosen:
            return False
        if named(name, exclude_topics):
            return False
        return not (exclude is not None and exclude.search(name))

    return keep


def _open_output(output, compression, max_bag_size, max_bag_duration, overwrite, library):
    output = pathlib.Path(output)
    if max_bag_size or max_bag_duration or output.suffix != '.mcap':
        return SplitBagWriter(
            split_directory(output),
            max_bag_size=max_bag_size,
            max_bag_duration=max_bag_duration,
            overwrite=overwrite,
            compression=compression,
            library=library,
        )
    if output.exists() and overwrite:
        output.unlink()
    return McapBagWriter(output, compression=compression, library=library)


def rewrite(
    inputs: Iterable,
    output,
    *,
    keep: Callable[[str], bool] = lambda name: True,
    start_offset: float = 0.0,
    duration: float | None = None,
    compression: str = 'zstd',
    max_bag_size: int = 0,
    max_bag_duration: float = 0.0,
    overwrite: bool = False,
    operation: str = 'convert',
) -> dict:
    """Copy the messages of every input bag (files or directories, merged in log-time order)
    that ``keep`` their topic and lie in [start + start_offset, + duration] s of the inputs'
    first log time into ``output``: a ``.mcap`` file, or a bag directory when splitting or when
    ``output`` has no ``.mcap`` suffix. Returns what was written."""
    files = [f for bag in inputs for f in files_of(bag)]
    for f in files:
        check_mcap(f)
        if not has_footer(f):
            raise BagError(f'{f}: truncated (no footer); robbit-bag recover it first')
    handles = [open(f, 'rb') for f in files]  # noqa: SIM115 - closed below
    try:
        readers = [make_reader(h) for h in handles]
        summaries = [r.get_summary() for r in readers]
        starts = [
            s.statistics.message_start_time
            for s in summaries
            if s is not None and s.statistics and s.statistics.message_count
        ]
        first = min(starts, default=0)
        lo = first + round(start_offset * 1e9)
        hi = None if duration is None else lo + round(duration * 1e9)
        writer = _open_output(
            output, compression, max_bag_size, max_bag_duration, overwrite, 'robbit-bag'
        )
        robbit = next(
            (dict(m.metadata) for r in readers for m in r.iter_metadata() if m.name == 'robbit'),
            None,
        )
        if robbit is not None:
            if isinstance(writer, SplitBagWriter):
                writer.add_metadata('robbit', robbit, every_file=True)
            else:
                writer.add_metadata('robbit', robbit)
        streams = [r.iter_messages(starting_at=lo, ending_at=hi) for r in readers]
        merged = heapq.merge(
            *(
                ((m.log_time, i, s, c, m) for s, c, m in stream)
                for i, stream in enumerate(streams)
            ),
            key=lambda item: (item[0], item[1]),
        )
        written = 0
        for _t, _i, schema, channel, message in merged:
            if not keep(channel.topic):
                continue
            if channel.topic not in writer.topics:
                writer.add_topic(
                    channel.topic,
                    schema.name,
                    parse_qos_profiles(channel.metadata.get('offered_qos_profiles', '')),
                    channel.metadata.get('topic_type_hash', ''),
                    schema.data.decode(),
                )
            writer.write(
                channel.topic,
                message.data,
                message.log_time,
                message.publish_time,
                message.sequence,
            )
            written += 1
        writer.add_metadata(
            'robbit_bag',
            {'operation': operation, 'inputs': json.dumps([str(f) for f in files])},
        )
        writer.close(custom_data={'robbit_bag': operation})
    except DAMAGE_ERRORS as error:
        raise BagError(f'damaged input ({type(error).__name__}: {error})') from None
    finally:
        for h in handles:
            h.close()
    return {
        'output': str(writer.path),
        'messages': written,
        'topics': writer.counts(),
        'files': len(writer.files) if isinstance(writer, SplitBagWriter) else 1,
    }


def _file_record(path: pathlib.Path) -> tuple[dict, dict[str, dict]]:
    """(the file entry of metadata.yaml, its topics) from a finished file's summary."""
    with open(path, 'rb') as f:
        summary = make_reader(f).get_summary()
    if summary is None:
        raise BagError(f'{path}: no summary section; robbit-bag recover it first')
    stats = summary.statistics
    counts = stats.channel_message_counts if stats else {}
    topics = {}
    for channel in summary.channels.values():
        schema = summary.schemas.get(channel.schema_id)
        topics[channel.topic] = {
            'name': channel.topic,
            'type': schema.name if schema else '',
            'offered_qos_profiles': parse_qos_profiles(
                channel.metadata.get('offered_qos_profiles', '')
            ),
            'type_hash': channel.metadata.get('topic_type_hash', ''),
            'count': counts.get(channel.id, 0),
        }
    total = stats.message_count if stats else 0
    entry = {
        'path': path.name,
        'start_ns': stats.message_start_time if total else 0,
        'end_ns': stats.message_end_time if total else 0,
        'count': total,
    }
    return entry, topics


def reindex(directory) -> dict:
    """Rebuild a bag directory's ``metadata.yaml`` from its files (as ``ros2 bag reindex``)."""
    directory = pathlib.Path(directory)
    if not directory.is_dir():
        raise BagError(
            f'{directory}: a single file; it needs no metadata.yaml (its summary section is its '
            'index; robbit-bag recover rebuilds that)'
        )
    try:
        files = bag_files(directory)
    except LayoutError as error:
        raise BagError(str(error)) from None
    entries, topics = [], {}
    for path in files:
        if not has_footer(path):
            raise BagError(f'{path}: truncated (no footer); robbit-bag recover {directory}')
        entry, file_topics = _file_record(path)
        entries.append(entry)
        for name, topic in file_topics.items():
            total = topics.setdefault(name, {**topic, 'count': 0})
            total['count'] += topic['count']
    custom = {}
    try:
        from robbit_bag.layout import read_metadata

        custom = read_metadata(directory).get('custom_data') or {}
    except LayoutError:
        pass
    metadata = directory_metadata(entries, topics.values(), custom_data=custom)
    write_metadata(directory, metadata)
    return metadata


def recover(path, output=None) -> list[tuple[pathlib.Path, str]]:
    """Make a bag whole again; [(file, what was done)].

    A file: every complete record into ``output`` (default ``<stem>-recovered.mcap`` beside it).
    A directory: each truncated file rewritten in place (the original kept as
    ``<file>.truncated``), then ``metadata.yaml`` rebuilt.
    """
    path = pathlib.Path(path)
    done = []
    if not path.is_dir():
        target = pathlib.Path(output) if output else path.with_name(f'{path.stem}-recovered.mcap')
        report = salvage_file(path, target)
        return [(target, describe_salvage(report))]
    if output:
        raise BagError('recover repairs a bag directory in place; give no --output')
    for f in files_of(path):
        if has_footer(f):
            done.append((f, 'complete'))
            continue
        kept = f.with_name(f.name + '.truncated')
        f.rename(kept)
        report = salvage_file(kept, f)
        done.append((f, describe_salvage(report) + f' (original kept as {kept.name})'))
    reindex(path)
    done.append((path / 'metadata.yaml', 'rebuilt from the files'))
    return done
