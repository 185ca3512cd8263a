"""The rosbag2 bag directory, ROS-free: ``<name>/metadata.yaml`` + ``<name>_0.mcap``, ``_1``, ...

rosbag2 (Jazzy, ``SequentialWriter``) writes a recording as a directory: one MCAP file per split,
named ``<name>_<index>.mcap``, and ``metadata.yaml`` whose body (under the key
``rosbag2_bagfile_information``) is the BagMetadata of the whole bag, version 9: every file with
its start, duration and message count, every topic with its total count, offered QoS and type
hash. rosbags' ``AnyReader([directory])`` and ``ros2 bag info/play`` open such a directory as
one bag; both trust ``metadata.yaml`` completely (so it is rewritten at every split and at the
end, and ``robbit-bag reindex`` rebuilds it from the files).

A bare ``.mcap`` file (the recorder without splitting) needs no ``metadata.yaml``: readers take
its summary instead. :func:`bag_files` lists the files of either kind in playback order.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
import os
import pathlib
import re

import yaml

METADATA_FILE = 'metadata.yaml'
METADATA_KEY = 'rosbag2_bagfile_information'
_INDEX = re.compile(r'_(\d+)\.mcap$')


class LayoutError(Exception):
    """A path that is neither an MCAP file nor a bag directory (with the reason)."""


def file_name(stem: str, index: int) -> str:
    """The name of a bag directory's index-th file, as rosbag2 names it."""
    return f'{stem}_{index}.mcap'


def split_directory(output) -> pathlib.Path:
    """The bag directory of a split recording asked for as ``output`` (``runs/x.mcap`` ->
    ``runs/x``; a path without the suffix is the directory itself)."""
    path = pathlib.Path(output)
    return path.with_suffix('') if path.suffix == '.mcap' else path


def _file_index(path: pathlib.Path) -> tuple[int, str]:
    match = _INDEX.search(path.name)
    return (int(match.group(1)) if match else -1, path.name)


def bag_files(path) -> list[pathlib.Path]:
    """The MCAP files of a bag in playback order: a file is itself; a directory's are those of
    its ``metadata.yaml`` when every one exists, else every ``*.mcap`` in it by split index."""
    path = pathlib.Path(path)
    if not path.exists():
        raise LayoutError(f'{path}: no such bag')
    if not path.is_dir():
        return [path]
    found = sorted(path.glob('*.mcap'), key=_file_index)
    meta_path = path / METADATA_FILE
    if meta_path.is_file():
        try:
            listed = [path / p for p in read_metadata(path).get('relative_file_paths', [])]
        except LayoutError:
            listed = []
        if listed and all(p.is_file() for p in listed):
            extra = [p for p in found if p not in listed]  # a file written after the last yaml
            return listed + extra
    if not found:
        raise LayoutError(f'{path}: a directory without .mcap files (not a bag)')
    return found


def read_metadata(directory) -> dict:
    """The BagMetadata of a bag directory's ``metadata.yaml`` (the body under its key)."""
    meta_path = pathlib.Path(directory) / METADATA_FILE
    try:
        loaded = yaml.safe_load(meta_path.read_text())
    except (OSError, yaml.YAMLError) as error:
        raise LayoutError(f'{meta_path}: cannot read it ({error})') from None
    if not isinstance(loaded, dict) or not isinstance(loaded.get(METADATA_KEY), dict):
        raise LayoutError(f'{meta_path}: no {METADATA_KEY} mapping (not a rosbag2 metadata file)')
    return loaded[METADATA_KEY]


def directory_metadata(
    files: Iterable[Mapping],
    topics: Iterable[Mapping],
    *,
    custom_data: Mapping[str, str] | None = None,
    ros_distro: str = 'jazzy',
) -> dict:
    """BagMetadata version 9 of a bag of several files, as rosbag2 writes ``metadata.yaml``.

    files: dicts with path (relative), start_ns, end_ns, count (messages in that file);
    topics: dicts with name, type, offered_qos_profiles (list of dicts), type_hash, count (the
    total over every file).
    """
    files, topics = list(files), list(topics)
    counted = [f for f in files if f['count']]
    start = min((f['start_ns'] for f in counted), default=0)
    end = max((f['end_ns'] for f in counted), default=0)
    return {
        'version': 9,
        'storage_identifier': 'mcap',
        'duration': {'nanoseconds': max(0, end - start)},
        'starting_time': {'nanoseconds_since_epoch': start},
        'message_count': sum(int(f['count']) for f in files),
        'topics_with_message_count': [
            {
                'topic_metadata': {
                    'name': t['name'],
                    'type': t['type'],
                    'serialization_format': 'cdr',
                    'offered_qos_profiles': [dict(p) for p in t.get('offered_qos_profiles', [])],
                    'type_description_hash': t.get('type_hash', '') or '',
                },
                'message_count': int(t['count']),
            }
            for t in topics
        ],
        'compression_format': '',
        'compression_mode': '',
        'relative_file_paths': [f['path'] for f in files],
        'files': [
            {
                'path': f['path'],
                'starting_time': {'nanoseconds_since_epoch': f['start_ns'] if f['count'] else 0},
                'duration': {
                    'nanoseconds': max(0, f['end_ns'] - f['start_ns']) if f['count'] else 0
                },
                'message_count': int(f['count']),
            }
            for f in files
        ],
        'custom_data': {str(k): str(v) for k, v in (custom_data or {}).items()},
        'ros_distro': ros_distro,
    }


def write_metadata(directory, metadata: Mapping) -> pathlib.Path:
    """Write ``metadata.yaml`` atomically (a reader never sees half a file); its path."""
    directory = pathlib.Path(directory)
    target = directory / METADATA_FILE
    temporary = directory / f'.{METADATA_FILE}.tmp'
    temporary.write_text(yaml.safe_dump({METADATA_KEY: dict(metadata)}, sort_keys=False))
    os.replace(temporary, target)
    return target
