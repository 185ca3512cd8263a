"""Write rosbag2-compatible MCAP files from serialized (CDR) ROS 2 messages, without rosbag2.

ROS-free core of the recorder node (robbit_bringup/recorder.py); its reader is
``robbit_bag.reader`` (the two sides of one storage format, as rosbag2_storage_mcap holds both).
It copies the conventions of rosbag2's MCAP storage plugin in Jazzy (docs/analysis.md, "The
file"):

- header profile ``ros2``;
- one Schema per message type, ``encoding = 'ros2msg'``, data = the root ``.msg`` text then
  every dependency (depth first, sorted, each once) as ``\\n`` + 80 ``=`` + ``\\nMSG: pkg/Type\\n``
  + its text, read from the installed ``share/<pkg>/msg/<Type>.msg``;
- one Channel per topic, ``message_encoding = 'cdr'``, metadata ``offered_qos_profiles`` (a YAML
  string, rosbag2 v9 enum spelling) and ``topic_type_hash`` (``RIHS01_<hex>``);
- messages with ``log_time`` = receive time and ``publish_time`` = source time, ``sequence``
  the publisher's sequence number (0 when unknown);
- chunked, with all indexes and statistics; a final ``rosbag2`` Metadata record
  (``serialized_metadata``, BagMetadata version 9) so ``ros2 bag info`` sees the bag.

Crash safety: ``flush()`` closes the open chunk and writes it out (mcap >= 1.6), so a killed
process loses at most what arrived since the last flush (docs/analysis.md).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
import json
import os
import pathlib
import re
import struct
import sys
import threading

from mcap.writer import CompressionType, IndexType, Writer
import yaml

SEPARATOR = '=' * 80
# rosbag2's primitive list (local_message_definition_source.cpp) plus wstring (docs/hardware.md).
PRIMITIVE_TYPES = frozenset(
    (
        'bool',
        'byte',
        'char',
        'float32',
        'float64',
        'int8',
        'uint8',
        'int16',
        'uint16',
        'int32',
        'uint32',
        'int64',
        'uint64',
        'string',
        'wstring',
    )
)
# The type at the start of each field line, as rosbag2's MSG_FIELD_TYPE_REGEX.
_FIELD_TYPE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+')

COMPRESSIONS = {
    'zstd': CompressionType.ZSTD,
    'lz4': CompressionType.LZ4,
    'none': CompressionType.NONE,
}

INFINITE_DURATION = {'sec': 9223372036, 'nsec': 854775807}  # rmw's "infinite", as rosbag2 writes


class DefinitionNotFoundError(LookupError):
    """No installed .msg file for a type."""


def _share_dirs() -> list[pathlib.Path]:
    prefixes = os.environ.get('AMENT_PREFIX_PATH') or sys.prefix
    return [pathlib.Path(p, 'share') for p in prefixes.split(os.pathsep) if p]


def split_type_name(type_name: str) -> tuple[str, str]:
    """'pkg/msg/Type' or 'pkg/Type' -> ('pkg', 'Type')."""
    parts = type_name.split('/')
    if len(parts) == 3 and parts[1] == 'msg':
        return parts[0], parts[2]
    if len(parts) == 2:
        return parts[0], parts[1]
    raise ValueError(f'not a message type name: {type_name!r}')


def _msg_file(type_name: str, suffix: str = '.msg') -> pathlib.Path:
    package, name = split_type_name(type_name)
    for share in _share_dirs():
        path = share / package / 'msg' / f'{name}{suffix}'
        if path.is_file():
            return path
    raise DefinitionNotFoundError(f'{type_name}: no share/{package}/msg/{name}{suffix} installed')


def msg_dependencies(text: str, package: str) -> list[str]:
    """Non-primitive field types of a .msg text as 'pkg/Type', sorted and unique (rosbag2)."""
    deps = set()
    for match in _FIELD_TYPE.finditer(text):
        field_type = match.group(1)
        if field_type in PRIMITIVE_TYPES:
            continue
        deps.add(field_type if '/' in field_type else f'{package}/{field_type}')
    return sorted(deps)


def message_definition(type_name: str) -> str:
    """The ``ros2msg`` schema text of a type, byte for byte as rosbag2 builds it."""
    seen: set[str] = set()

    def append(name: str) -> str:
        package, _ = split_type_name(name)
        text = _msg_file(name).read_text()
        result = text
        for dep in msg_dependencies(text, package):
            dep_package, dep_name = split_type_name(dep)
            key = f'{dep_package}/{dep_name}'
            if key in seen:
                continue
            seen.add(key)
            result += f'\n{SEPARATOR}\nMSG: {dep}\n' + append(dep)
        return result

    return append(type_name)


def type_hash(type_name: str) -> str:
    """The REP-2011 hash 'RIHS01_<hex>' from the installed type description JSON ('' if none)."""
    try:
        description = json.loads(_msg_file(type_name, '.json').read_text())
    except (DefinitionNotFoundError, ValueError):
        return ''
    package, name = split_type_name(type_name)
    for entry in description.get('type_hashes', ()):
        if entry.get('type_name') == f'{package}/msg/{name}':
            return entry.get('hash_string', '')
    return ''


def has_header_first(definition: str) -> bool:
    """Whether the first field of a definition is a std_msgs/Header or a Time (e.g. Clock)."""
    for line in definition.splitlines():
        line = line.split('#', 1)[0].strip()
        if line:
            return line.split()[0] in (
                'std_msgs/Header',
                'Header',
                'builtin_interfaces/Time',
            )
    return False


def leading_stamp_ns(data: bytes) -> int | None:
    """The leading builtin_interfaces/Time of a CDR message (header.stamp) in ns, or None.

    CDR: 4-byte encapsulation (byte 1: 0x01 little-endian, 0x00 big-endian), then int32 sec and
    uint32 nanosec at offsets 4 and 8.
    """
    if len(data) < 12:
        return None
    order = '<' if data[1] & 1 else '>'
    sec, nanosec = struct.unpack_from(order + 'iI', data, 4)
    return sec * 1_000_000_000 + nanosec


# -- QoS ------------------------------------------------------------------------------------


def qos_dict(
    *,
    reliability: str = 'reliable',
    durability: str = 'volatile',
    history: str = 'unknown',
    depth: int = 0,
    deadline=None,
    lifespan=None,
    liveliness: str = 'automatic',
    liveliness_lease_duration=None,
    avoid_ros_namespace_conventions: bool = False,
) -> dict:
    """One offered QoS profile in rosbag2's v9 layout (lower-case enum strings, {sec, nsec})."""
    return {
        'history': history,
        'depth': int(depth),
        'reliability': reliability,
        'durability': durability,
        'deadline': dict(deadline or INFINITE_DURATION),
        'lifespan': dict(lifespan or INFINITE_DURATION),
        'liveliness': liveliness,
        'liveliness_lease_duration': dict(liveliness_lease_duration or INFINITE_DURATION),
        'avoid_ros_namespace_conventions': bool(avoid_ros_namespace_conventions),
    }


def qos_profiles_yaml(profiles: Sequence[Mapping]) -> str:
    """The channel's ``offered_qos_profiles`` string: a YAML sequence, one entry per publisher."""
    if not profiles:
        return ''
    return yaml.safe_dump([dict(p) for p in profiles], sort_keys=False, default_flow_style=False)


def parse_qos_profiles(text: str) -> list[dict]:
    """Inverse of qos_profiles_yaml; accepts rosbag2 v8 integer enums too."""
    if not text:
        return []
    profiles = yaml.safe_load(text) or []
    v8 = {
        'reliability': {1: 'reliable', 2: 'best_effort'},
        'durability': {1: 'transient_local', 2: 'volatile'},
    }
    for profile in profiles:
        for key, names in v8.items():
            if isinstance(profile.get(key), int):
                profile[key] = names.get(profile[key], 'system_default')
    return profiles


def adapt_qos_to_offers(offers: Sequence[Mapping]) -> dict:
    """rosbag2's subscription rule (Rosbag2QoS::adapt_request_to_offers).

    Reliable only if every publisher offers reliable, transient-local only if every publisher
    offers it; otherwise best effort / volatile, which match any offer.
    Returns {'reliability', 'durability'}.
    """
    offers = list(offers)
    reliable = bool(offers) and all(o.get('reliability') == 'reliable' for o in offers)
    transient = bool(offers) and all(o.get('durability') == 'transient_local' for o in offers)
    return {
        'reliability': 'reliable' if reliable else 'best_effort',
        'durability': 'transient_local' if transient else 'volatile',
    }


# -- rosbag2 BagMetadata ----------------------------------------------------------------------


def bag_metadata(
    *,
    relative_path: str,
    topics: Iterable[Mapping],
    start_ns: int,
    end_ns: int,
    compression: str = '',
    custom_data: Mapping[str, str] | None = None,
    ros_distro: str = 'jazzy',
) -> dict:
    """BagMetadata version 9 as a dict (the body of metadata.yaml / the rosbag2 record).

    topics: dicts with name, type, offered_qos_profiles (list of dicts), type_hash, count.
    """
    topics = list(topics)
    total = sum(int(t['count']) for t in topics)
    duration = max(0, end_ns - start_ns) if total else 0
    start = start_ns if total else 0
    return {
        'version': 9,
        'storage_identifier': 'mcap',
        'duration': {'nanoseconds': duration},
        'starting_time': {'nanoseconds_since_epoch': start},
        'message_count': total,
        'topics_with_message_count': [
            {
                'topic_metadata': {
                    'name': t['name'],
                    'type': t['type'],
                    'serialization_format': 'cdr',
                    'offered_qos_profiles': [dict(p) for p in t.get('offered_qos_profiles', [])],
                    'type_description_hash': t.get('type_hash', ''),
                },
                'message_count': int(t['count']),
            }
            for t in topics
        ],
        # rosbag2 writes compression only for file/message mode; MCAP compresses chunks itself.
        'compression_format': '',
        'compression_mode': '',
        'relative_file_paths': [relative_path],
        'files': [
            {
                'path': relative_path,
                'starting_time': {'nanoseconds_since_epoch': start},
                'duration': {'nanoseconds': duration},
                'message_count': total,
            }
        ],
        'custom_data': dict(custom_data or {}),
        'ros_distro': ros_distro,
    }


# -- the writer -------------------------------------------------------------------------------


class McapBagWriter:
    """Raw CDR messages in, a rosbag2-convention MCAP file out. Thread safe.

    :param path: output file (``.mcap``); the parent directory is created.
    :param compression: 'zstd', 'lz4' or 'none' (chunk compression).
    :param chunk_size: bytes after which a chunk is closed even between flushes.
    :param fsync: also fsync on every flush (power-loss safety, not only process kill).
    :param library: the header's library string.
    """

    def __init__(
        self,
        path,
        *,
        compression: str = 'zstd',
        chunk_size: int = 1 << 20,
        fsync: bool = False,
        library: str = 'robbit_recorder',
        overwrite: bool = False,
    ) -> None:
        if compression not in COMPRESSIONS:
            raise ValueError(
                f'compression must be one of {sorted(COMPRESSIONS)}, got {compression!r}'
            )
        self.path = pathlib.Path(path)
        if self.path.exists() and not overwrite:
            raise FileExistsError(f'{self.path} exists (set overwrite to replace it)')
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.compression = compression
        self._fsync = fsync
        self._lock = threading.Lock()
        self._file = open(self.path, 'wb')  # noqa: SIM115 - closed in close()
        self._writer = Writer(
            self._file,
            chunk_size=chunk_size,
            compression=COMPRESSIONS[compression],
            index_types=IndexType.ALL,
        )
        self._writer.start(profile='ros2', library=library)
        self._schemas: dict[str, int] = {}
        self.topics: dict[str, dict] = {}  # name -> {type, channel_id, qos, hash, count, ...}
        self.start_ns: int | None = None
        self.end_ns: int | None = None
        self.closed = False

    def add_topic(
        self,
        name: str,
        type_name: str,
        offered_qos: Sequence[Mapping] = (),
        topic_type_hash: str | None = None,
        definition: str | None = None,
    ) -> int:
        """Register a topic (schema once per type, one channel); returns its channel id.

        definition defaults to the installed .msg text (message_definition); topic_type_hash to
        the installed type description's hash.
        """
        with self._lock:
            if name in self.topics:
                return self.topics[name]['channel_id']
            if definition is None:
                definition = message_definition(type_name)
            if topic_type_hash is None:
                topic_type_hash = type_hash(type_name)
            schema_id = self._schemas.get(type_name)
            if schema_id is None:
                schema_id = self._writer.register_schema(
                    name=type_name, encoding='ros2msg', data=definition.encode()
                )
                self._schemas[type_name] = schema_id
            channel_id = self._writer.register_channel(
                topic=name,
                message_encoding='cdr',
                schema_id=schema_id,
                metadata={
                    'offered_qos_profiles': qos_profiles_yaml(offered_qos),
                    'topic_type_hash': topic_type_hash,
                },
            )
            self.topics[name] = {
                'name': name,
                'type': type_name,
                'channel_id': channel_id,
                'offered_qos_profiles': [dict(p) for p in offered_qos],
                'type_hash': topic_type_hash,
                'stamped': has_header_first(definition),
                'count': 0,
            }
            return channel_id

    def write(
        self,
        name: str,
        data: bytes,
        log_time: int,
        publish_time: int | None = None,
        sequence: int = 0,
    ):
        """Append one serialized message; times in ns. publish_time defaults to log_time.

        sequence: the publisher's sequence number of the message (uint32; 0 when unknown).
        """
        with self._lock:
            topic = self.topics[name]
            self._writer.add_message(
                channel_id=topic['channel_id'],
                log_time=log_time,
                data=data,
                publish_time=log_time if publish_time is None else publish_time,
                sequence=sequence,
            )
            topic['count'] += 1
            if self.start_ns is None or log_time < self.start_ns:
                self.start_ns = log_time
            if self.end_ns is None or log_time > self.end_ns:
                self.end_ns = log_time

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        with self._lock:
            self._writer.add_metadata(name, {str(k): str(v) for k, v in data.items()})

    def flush(self) -> None:
        """Close the open chunk and push everything to the OS (and the disk with fsync)."""
        with self._lock:
            if self.closed:
                return
            self._writer.flush()
            if self._fsync:
                os.fsync(self._file.fileno())

    def counts(self) -> dict[str, int]:
        with self._lock:
            return {name: t['count'] for name, t in self.topics.items()}

    def close(self, custom_data: Mapping[str, str] | None = None) -> None:
        """Write the rosbag2 record and the summary, then close the file. Idempotent."""
        with self._lock:
            if self.closed:
                return
            metadata = bag_metadata(
                relative_path=self.path.name,
                topics=self.topics.values(),
                start_ns=self.start_ns or 0,
                end_ns=self.end_ns or 0,
                custom_data=custom_data,
            )
            self._writer.add_metadata(
                'rosbag2', {'serialized_metadata': yaml.safe_dump(metadata, sort_keys=False)}
            )
            self._writer.finish()
            self._file.flush()
            os.fsync(self._file.fileno())
            self._file.close()
            self.closed = True
