"""Read a bag that is one MCAP file or a rosbag2 bag directory of several (a split recording) as
one bag. ROS-free; the per-file reading is ``robbit_bag.reader``'s.

``read_bag`` and ``read_columns`` take the same arguments as the reader's functions of the same
names and give the same ``Run``: for a directory each file is read in turn and every topic's
messages are joined in log-time order; metadata records come from every file (a later file's
record of a name wins, as within one file), and a salvage report adds up the files' reports.
"""

from __future__ import annotations

from collections.abc import Iterable
import pathlib

import numpy as np

from robbit_bag import reader
from robbit_bag.layout import LayoutError, bag_files
from robbit_bag.reader import BagError, ColumnTopic, Run, TopicData


def files_of(path) -> list[pathlib.Path]:
    """The MCAP files of a bag (a file, or a bag directory's in order); BagError if none."""
    try:
        return bag_files(path)
    except LayoutError as error:
        raise BagError(str(error)) from None


def read_bag(path, topics: Iterable[str] | None = None, *, salvage: bool = False) -> Run:
    """``reader.read_bag`` for a file or a bag directory (its files joined into one Run)."""
    files = files_of(path)
    topics = list(topics) if topics is not None else None
    if len(files) == 1:
        return reader.read_bag(files[0], topics, salvage=salvage)
    runs = [reader.read_bag(f, topics, salvage=salvage) for f in files]
    joined = Run(pathlib.Path(path), _join_topics(runs), _join_metadata(runs))
    if salvage:
        joined.salvage = _join_salvage([r.salvage for r in runs])
    return joined


def read_columns(path, wanted, *, start: float | None = None, end=None) -> Run:
    """``reader.read_columns`` for a file or a bag directory (columns joined per topic)."""
    files = files_of(path)
    if len(files) == 1:
        return reader.read_columns(files[0], wanted, start=start, end=end)
    runs = [reader.read_columns(f, wanted, start=start, end=end) for f in files]
    topics: dict[str, ColumnTopic] = {}
    for name in dict.fromkeys(n for r in runs for n in r.topics):
        parts = [r.topics[name] for r in runs if name in r.topics]
        first = parts[0]
        joined = ColumnTopic(name, first.type, first.fields, first.schema)
        log = np.concatenate([p.log_time_ns for p in parts])
        order = np.argsort(log, kind='stable')
        joined.log_time_ns = log[order]
        joined.stamp_ns = np.concatenate([p.stamp_ns for p in parts])[order]
        joined.columns = {
            f: np.concatenate([p.columns[f] for p in parts])[order] for f in first.fields
        }
        topics[name] = joined
    return Run(pathlib.Path(path), topics, _join_metadata(runs))


def _join_topics(runs: list[Run]) -> dict[str, TopicData]:
    topics: dict[str, TopicData] = {}
    for name in dict.fromkeys(n for r in runs for n in r.topics):
        parts = [r.topics[name] for r in runs if name in r.topics]
        first = parts[0]
        joined = TopicData(name, first.type, schema=first.schema)
        log = np.concatenate([p.log_time_ns for p in parts])
        order = np.argsort(log, kind='stable')
        raw = [d for p in parts for d in p.raw]
        joined.raw = [raw[i] for i in order]
        joined.log_time_ns = log[order]
        joined.publish_time_ns = np.concatenate([p.publish_time_ns for p in parts])[order]
        joined.stamp_ns = np.concatenate([p.stamp_ns for p in parts])[order]
        topics[name] = joined
    return topics


def _join_metadata(runs: list[Run]) -> dict[str, dict[str, str]]:
    metadata: dict[str, dict[str, str]] = {}
    for run in runs:
        metadata.update(run.metadata)
    return metadata


def _join_salvage(reports: list[dict | None]) -> dict:
    reports = [r for r in reports if r]
    joined = {
        'truncated': any(r.get('truncated') for r in reports),
        'messages': sum(r.get('messages', 0) for r in reports),
        'bytes_lost': sum(r.get('bytes_lost', 0) for r in reports),
        'files': len(reports),
    }
    for report in reports:  # the damaged file's details (a crash cuts the last file only)
        if report.get('truncated') or report.get('damaged_chunks'):
            joined.update({k: v for k, v in report.items() if k not in joined})
            joined['messages'] = sum(r.get('messages', 0) for r in reports)
    return joined
