"""Read Robbit bags (rosbag2-convention MCAP) into per-topic arrays; salvage truncated files.

ROS-free: decoding uses the definitions embedded in the file (mcap_ros2's ``DecoderFactory``),
so no ROS install or typestore is needed.

- ``read_bag(path, topics=None)`` reads a finished bag (footer, summary, indexes) in log-time
  order and raises ``BagError`` with a hint for a truncated one (a recorder killed mid-run).
- ``read_bag(path, salvage=True)`` reads every complete record of a truncated file with the
  non-seeking stream reader (research/rosbag2_mcap.md §5) and says how much was lost.
- ``salvage_file(src, dst)`` rewrites a truncated file as a valid, indexed MCAP (like
  ``mcap recover``), readable by rosbags and ``ros2 bag``.

Speed: messages are kept as raw CDR; ``TopicData.field`` reads a field of every message at once
with numpy at its CDR offset when the type has a fixed layout (scalars plus one string, e.g.
RobotState, PoseStamped), and falls back to the mcap_ros2 decoder otherwise (MotorState with
its two strings); both give the same values (tested).

Times: ``stamp_ns`` is ``header.stamp`` when the type has one (when the sample was taken), else
the log time; ``log_time_ns`` is when the recorder received it (sim time in the stack).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
import json
import os
import pathlib
import struct
import zlib

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import (
    Channel,
    Chunk,
    DataEnd,
    Footer,
    Header,
    Message,
    Metadata,
    Schema,
)
from mcap.stream_reader import StreamReader
from mcap_ros2.decoder import DecoderFactory
import numpy as np

MCAP_MAGIC = b'\x89MCAP0\r\n'


class BagError(Exception):
    """A bag that cannot be read as asked (missing, not MCAP, truncated)."""


def _damage_errors() -> tuple[type[BaseException], ...]:
    errors = [McapError, struct.error, ValueError, KeyError, IndexError, EOFError, zlib.error]
    try:
        import zstandard

        errors.append(zstandard.ZstdError)
    except ImportError:
        pass
    try:
        import lz4.frame  # noqa: F401 - LZ4FrameError is a RuntimeError

        errors.append(RuntimeError)
    except ImportError:
        pass
    return tuple(errors)


# What the mcap readers raise on damaged bytes (beyond McapError).
DAMAGE_ERRORS = _damage_errors()


_PRIMITIVE_DTYPES = {
    'bool': '?',
    'byte': 'u1',
    'char': 'u1',
    'int8': 'i1',
    'uint8': 'u1',
    'int16': 'i2',
    'uint16': 'u2',
    'int32': 'i4',
    'uint32': 'u4',
    'float32': 'f4',
    'int64': 'i8',
    'uint64': 'u8',
    'float64': 'f8',
}


def parse_ros2msg(name: str, text: str) -> dict[str, list[tuple[str, str]]]:
    """{type: [(field type, field name), ...]} of a ros2msg schema (root under `name`)."""
    types, current = {}, name
    types[current] = []
    for line in text.splitlines():
        if line.startswith('MSG:'):
            current = line.split()[1]
            types[current] = []
            continue
        line = line.split('#', 1)[0].strip()
        if not line or line.startswith('==='):
            continue
        parts = line.split()
        if len(parts) < 2 or '=' in parts[1] or (len(parts) > 2 and parts[2].startswith('=')):
            continue  # constants
        types[current].append((parts[0], parts[1]))
    return types


def _resolve(types: dict, field_type: str, package: str) -> str | None:
    candidates = [field_type, f'{package}/{field_type}']
    if field_type.count('/') == 2:  # pkg/msg/Type
        pkg, _, leaf = field_type.split('/')
        candidates.append(f'{pkg}/{leaf}')
    for candidate in candidates:
        if candidate in types:
            return candidate
        pkg, _, leaf = candidate.partition('/')
        if f'{pkg}/msg/{leaf}' in types:
            return f'{pkg}/msg/{leaf}'
    return None


def fixed_layout(type_name: str, schema_text: str, sample: bytes):
    """{field path: (offset, dtype)} of a CDR message laid out like `sample`, or None.

    Only for messages of scalar fields plus at most one string (e.g. header.frame_id): then
    every message of the same length has the same offsets, and fields are read for all
    messages at once with numpy. CDR aligns each primitive to its size, counted from the end
    of the 4-byte encapsulation header.
    """
    types = parse_ros2msg(type_name, schema_text)
    if len(sample) < 4 or not sample[1] & 1:
        return None  # big-endian or empty: use the decoder
    layout, strings = {}, 0
    pos = 4

    def walk(tname: str, prefix: str) -> bool:
        nonlocal pos, strings
        package = tname.split('/')[0]
        for ftype, fname in types[tname]:
            if '[' in ftype or '<' in ftype:
                return False  # arrays, sequences, bounded strings
            if ftype in ('string', 'wstring'):
                strings += 1
                pos = 4 + (-(-(pos - 4) // 4)) * 4
                if ftype == 'wstring' or strings > 1 or pos + 4 > len(sample):
                    return False
                length = int.from_bytes(sample[pos : pos + 4], 'little')
                pos += 4 + length
                continue
            if ftype in _PRIMITIVE_DTYPES:
                dtype = np.dtype(_PRIMITIVE_DTYPES[ftype]).newbyteorder('<')
                pos = 4 + (-(-(pos - 4) // dtype.itemsize)) * dtype.itemsize
                layout[prefix + fname] = (pos, dtype)
                pos += dtype.itemsize
                continue
            nested = _resolve(types, ftype, package)
            if nested is None or not walk(nested, prefix + fname + '.'):
                return False
        return True

    if not walk(type_name, '') or pos > len(sample):
        return None
    return layout


@dataclass
class TopicData:
    """One topic's messages in log-time order: raw CDR, time arrays [ns], fields on demand."""

    name: str
    type: str
    raw: list = field(default_factory=list)
    log_time_ns: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    publish_time_ns: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    stamp_ns: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    schema: object = None  # mcap Schema: decoder and layout come from it
    _messages: list | None = None
    _layout: dict | None = None
    _matrix: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.raw)

    @property
    def t(self) -> np.ndarray:
        """Sample times [s] (header.stamp, else log time)."""
        return self.stamp_ns * 1e-9

    @property
    def messages(self) -> list:
        """Every message decoded by mcap_ros2 (from the embedded definition), cached."""
        if self._messages is None:
            decoder = DecoderFactory().decoder_for('cdr', self.schema)
            self._messages = [decoder(data) for data in self.raw]
        return self._messages

    def _fast(self):
        """(layout, uint8 matrix) when every message has the same fixed layout, else None."""
        if self._layout is None:
            self._layout = {}
            if self.raw and self.schema is not None and self.schema.encoding == 'ros2msg':
                size = len(self.raw[0])
                if all(len(d) == size for d in self.raw):
                    layout = fixed_layout(self.type, self.schema.data.decode(), self.raw[0])
                    if layout:
                        self._layout = layout
                        self._matrix = np.frombuffer(b''.join(self.raw), np.uint8).reshape(
                            len(self.raw), size
                        )
        return (self._layout, self._matrix) if self._layout else None

    def field(self, path: str, dtype=float) -> np.ndarray:
        """A field as an array, e.g. 'x', 'pose.position.x', 'in_contact'."""
        fast = self._fast()
        if fast is not None and path in fast[0]:
            offset, ftype = fast[0][path]
            column = fast[1][:, offset : offset + ftype.itemsize]
            return np.ascontiguousarray(column).view(ftype).ravel().astype(dtype)
        names = path.split('.')

        def get(msg):
            for name in names:
                msg = getattr(msg, name)
            return msg

        return np.fromiter((get(m) for m in self.messages), dtype=dtype, count=len(self))

    def _stamps(self) -> np.ndarray | None:
        """header.stamp (or Clock.clock) of every message [ns], None if the type has none."""
        if not self.raw:
            return None
        for prefix in ('header.stamp.', 'clock.'):
            fast = self._fast()
            if fast is not None and prefix + 'sec' in fast[0]:
                sec = self.field(prefix + 'sec', np.int64)
                return sec * 1_000_000_000 + self.field(prefix + 'nanosec', np.int64)
        first = self.messages[0]
        if _stamp_ns(first) is None:
            return None
        return np.array([_stamp_ns(m) for m in self.messages], np.int64)


@dataclass
class Run:
    """A bag's contents: topics by absolute name, metadata records, salvage report."""

    path: pathlib.Path
    topics: dict[str, TopicData]
    metadata: dict[str, dict[str, str]]
    salvage: dict | None = None

    def topic(self, name: str) -> TopicData | None:
        """A topic by absolute name or relative tail ('sim/state' finds /robbit/sim/state)."""
        return self.topics.get(name) or next(
            (t for n, t in self.topics.items() if n.endswith('/' + name.lstrip('/'))), None
        )

    def count(self, name: str) -> int:
        topic = self.topic(name)
        return 0 if topic is None else len(topic)

    @property
    def parameters(self) -> dict:
        """The run's parameters from the recorder's robbit record ({} if none)."""
        try:
            return json.loads(self.metadata.get('robbit', {}).get('parameters', '{}')) or {}
        except ValueError:
            return {}


def _stamp_ns(msg) -> int | None:
    header = getattr(msg, 'header', None)
    stamp = getattr(header, 'stamp', None) if header is not None else getattr(msg, 'clock', None)
    if stamp is None or not hasattr(stamp, 'nanosec'):
        return None
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def _finish(topics: dict[str, TopicData], rows: dict[str, list]) -> dict[str, TopicData]:
    """rows[name] = [(log_time, publish_time, raw bytes)] in any order -> sorted TopicData."""
    for name, items in rows.items():
        data = topics[name]
        if not items:
            continue
        log_time = np.array([r[0] for r in items], np.int64)
        publish = np.array([r[1] for r in items], np.int64)
        order = np.argsort(log_time, kind='stable')
        data.log_time_ns, data.publish_time_ns = log_time[order], publish[order]
        data.raw = [items[i][2] for i in order]
        stamps = data._stamps()
        data.stamp_ns = data.log_time_ns.copy() if stamps is None else stamps
    return topics


def _selected(name: str, topics: Iterable[str] | None) -> bool:
    if topics is None:
        return True
    return any(name == t or name.endswith('/' + t.lstrip('/')) for t in topics)


def has_footer(path) -> bool:
    """True when the file ends with the MCAP magic (it was finished)."""
    size = os.path.getsize(path)
    if size < 2 * len(MCAP_MAGIC):
        return False
    with open(path, 'rb') as f:
        f.seek(-len(MCAP_MAGIC), os.SEEK_END)
        return f.read() == MCAP_MAGIC


def check_mcap(path) -> pathlib.Path:
    """The MCAP file at ``path`` (or the one in a directory); BagError saying what it is if it
    is none: missing, empty, a text file, other bytes, or cut inside the magic."""
    return _check(path)


def _check(path) -> pathlib.Path:
    path = pathlib.Path(path)
    if not path.exists():
        raise BagError(f'{path}: no such bag')
    if path.is_dir():
        found = sorted(path.glob('*.mcap'))
        if len(found) != 1:
            raise BagError(f'{path}: a directory with {len(found)} .mcap files; give the file')
        path = found[0]
    try:
        with open(path, 'rb') as f:
            head = f.read(64)
    except OSError as error:
        raise BagError(f'{path}: cannot read it ({error.strerror})') from None
    if head.startswith(MCAP_MAGIC):
        return path
    if not head:
        raise BagError(f'{path}: empty file (0 bytes; a recorder that never flushed leaves one)')
    if MCAP_MAGIC.startswith(head):
        raise BagError(f'{path}: {len(head)} bytes, cut inside the MCAP magic: nothing to read')
    raise BagError(f'{path}: not an MCAP file ({_what_bytes(head)})')


def _what_bytes(head: bytes) -> str:
    """A few words on what a file that is not MCAP starts with."""
    text = None
    for cut in range(4):  # the 64 bytes read may end inside a UTF-8 character
        try:
            text = head[: len(head) - cut].decode('utf-8')
            break
        except UnicodeDecodeError:
            continue
    if text is not None and all(c.isprintable() or c in '\t\n\r' for c in text):
        lines = text.strip().splitlines()
        return f'a text file starting {lines[0][:30]!r}' if lines else 'a text file of blanks'
    return f'starts with bytes {head[:8].hex(" ")}'


def read_bag(path, topics: Iterable[str] | None = None, *, salvage: bool = False) -> Run:
    """Read a bag; `topics` (absolute or relative tails) limits what is decoded."""
    path = _check(path)
    topics = list(topics) if topics is not None else None
    if not has_footer(path):
        if not salvage:
            raise BagError(
                f'{path}: truncated (no MCAP footer: the recorder was killed or is still '
                'writing); use --salvage to read every complete message'
            )
        return _read_stream(path, topics)
    try:
        # --salvage also checks the chunk CRCs (+80 % read time): a flipped bit in a chunk
        # can decode to wrong values without an error
        run = _read_indexed(path, topics, validate_crcs=salvage)
    except BagError:
        if not salvage:
            raise
        run = _read_stream(path, topics)  # damaged inside: every record that is intact
        run.salvage['truncated'] = False
        return run
    if salvage:
        run.salvage = {'truncated': False, 'bytes_lost': 0, 'messages': _total(run)}
    return run


def _total(run: Run) -> int:
    return sum(len(t) for t in run.topics.values())


def _read_indexed(path: pathlib.Path, topics, validate_crcs: bool = False) -> Run:
    try:
        with open(path, 'rb') as f:
            reader = make_reader(
                f, validate_crcs=validate_crcs, decoder_factories=[DecoderFactory()]
            )
            summary = reader.get_summary()
            if summary is None:
                raise BagError(f'{path}: no summary section; use --salvage')
            result = {
                c.topic: TopicData(
                    c.topic, summary.schemas[c.schema_id].name, schema=summary.schemas[c.schema_id]
                )
                for c in summary.channels.values()
                if _selected(c.topic, topics) and c.schema_id in summary.schemas
            }
            rows = {name: [] for name in result}
            if result:
                # File order (sorted per topic in _finish): a log-time merge costs more than
                # the decoding.
                for _schema, channel, message in reader.iter_messages(
                    topics=list(result), log_time_order=False
                ):
                    rows[channel.topic].append(
                        (message.log_time, message.publish_time, message.data)
                    )
            metadata = {}
            for record in reader.iter_metadata():
                metadata[record.name] = dict(record.metadata)  # the last record of a name wins
    except DAMAGE_ERRORS as error:
        raise BagError(
            f'{path}: damaged MCAP ({type(error).__name__}: {error}); try --salvage'
        ) from error
    return Run(path, _finish_or_fail(path, result, rows), metadata)


def _finish_or_fail(path, topics, rows) -> dict[str, TopicData]:
    """_finish; BagError naming the topic whose messages do not decode (damaged bytes)."""
    for name in topics:
        try:
            _finish({name: topics[name]}, {name: rows[name]})
        except DAMAGE_ERRORS as error:
            raise BagError(
                f'{path}: messages of {name} do not decode ({type(error).__name__}: {error}): '
                'damaged data; try --salvage'
            ) from error
    return topics


@dataclass
class DamagedChunk:
    """A complete chunk whose content is damaged (decompression or CRC fails): skipped."""

    chunk: Chunk
    reason: str


def iter_complete_records(f):
    """(record, end offset of its top-level record) for every complete record of a file.

    Stops quietly at the first incomplete or damaged top-level record (a truncated file ends
    inside one); chunks are opened here so that a chunk counts only when it is complete, and
    a chunk whose content is damaged is yielded as a :class:`DamagedChunk` and skipped.
    """
    reader = StreamReader(f, emit_chunks=True)
    records = reader.records
    while True:
        try:
            record = next(records)
        except StopIteration:
            return
        except Exception:
            return
        end = f.tell()
        if isinstance(record, Chunk):
            try:
                inner = list(_chunk_records(record))
            except DAMAGE_ERRORS as error:
                yield DamagedChunk(record, f'{type(error).__name__}: {error}'), end
                continue
            for inner_record in inner:
                yield inner_record, end
            continue
        yield record, end
        if isinstance(record, Footer):
            return


def _chunk_records(chunk: Chunk):
    """The records of a chunk; raises on damage (decompression, CRC, a cut record)."""
    data = _chunk_bytes(chunk)
    if chunk.uncompressed_crc and zlib.crc32(data.getbuffer()) != chunk.uncompressed_crc:
        raise ValueError('chunk CRC mismatch')
    inner = StreamReader(data, skip_magic=True).records
    while True:
        try:
            yield next(inner)
        except StopIteration:
            return
        except McapError:  # EndOfFile at the end of the chunk's records
            if data.tell() < len(data.getbuffer()):
                raise
            return


def _chunk_bytes(chunk: Chunk):
    import io

    if chunk.compression == 'zstd':
        import zstandard

        data = zstandard.ZstdDecompressor().decompress(
            chunk.data, max_output_size=chunk.uncompressed_size
        )
    elif chunk.compression == 'lz4':
        import lz4.frame

        data = lz4.frame.decompress(chunk.data)
    else:
        data = chunk.data
    return io.BytesIO(data)


class _ScanEnd(int):
    """Bytes used by complete records; ``data_complete``: the DataEnd record was among them
    (a cut after it lost only the summary, no message); ``damaged``: the (start, end) message
    times [ns] of each damaged chunk skipped."""

    def __new__(cls, value: int, data_complete: bool = False, damaged=()):
        self = super().__new__(cls, value)
        self.data_complete = data_complete
        self.damaged = list(damaged)
        return self


def _scan(path: pathlib.Path):
    """Schemas, channels, messages (in file order), metadata and bytes used of any MCAP file;
    the last also tells whether the data section was complete (its DataEnd record came)."""
    schemas, channels, messages, metadata = {}, {}, [], []
    used = _ScanEnd(len(MCAP_MAGIC))
    with open(path, 'rb') as f:
        for record, end in iter_complete_records(f):
            used = _ScanEnd(end, used.data_complete or isinstance(record, DataEnd), used.damaged)
            if isinstance(record, DamagedChunk):
                used.damaged.append(
                    (record.chunk.message_start_time, record.chunk.message_end_time)
                )
            elif isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                channels[record.id] = record
            elif isinstance(record, Message):
                messages.append(record)
            elif isinstance(record, Metadata):
                metadata.append(record)
    return schemas, channels, messages, metadata, used


_CHUNK_OPCODE = 0x06


def _partial_chunk_span(path, offset: int) -> tuple[int, int] | None:
    """(message_start_time, message_end_time) [ns] of an incomplete chunk at ``offset``, when
    its header made it to the file (opcode, length, then the two times)."""
    with open(path, 'rb') as f:
        f.seek(offset)
        head = f.read(25)
    if len(head) < 25 or head[0] != _CHUNK_OPCODE:
        return None
    start, end = struct.unpack_from('<QQ', head, 9)
    return (start, end) if start <= end else None


def _statistics(path):
    """The Statistics record of a finished file's summary, None if it cannot be read."""
    try:
        with open(path, 'rb') as f:
            summary = make_reader(f).get_summary()
    except DAMAGE_ERRORS:
        return None
    return None if summary is None else summary.statistics


def _flush_period(metadata_records) -> float | None:
    """The recorder's flush_period [s] from its robbit record: at most this much of the
    recording was still in memory when it was killed."""
    for record in metadata_records:
        if record.name == 'robbit':
            try:
                return float(json.loads(record.metadata.get('recorder', '{}'))['flush_period'])
            except (ValueError, KeyError, TypeError):
                return None
    return None


def _salvage_report(path, messages, used, chunk_bytes_per_message, metadata_records=()) -> dict:
    """What a truncated file held and what it lost: the lost time (an incomplete chunk's span,
    else up to the recorder's flush period after the last message) and, from the recorded
    message rate, about how many messages that was."""
    size = os.path.getsize(path)
    lost = max(0, size - used)
    times = [m.log_time for m in messages]
    until = max(times, default=None)
    span = (until - min(times)) * 1e-9 if times else 0.0
    rate = (len(times) - 1) / span if span > 0 else None
    time_lost, basis = None, None
    partial = _partial_chunk_span(path, used) if lost else None
    stats = _statistics(path) if has_footer(path) else None
    if getattr(used, 'data_complete', False):
        time_lost, basis = 0.0, 'data section complete'
    elif stats is not None:
        # A finished file whose scan stopped at a damaged record: its summary says what the
        # data section held.
        time_lost = max(0, stats.message_end_time - (until or stats.message_start_time)) * 1e-9
        basis = 'damaged record'
    elif partial is not None:
        time_lost = max(0.0, (partial[1] - max(partial[0], until or partial[0])) * 1e-9)
        basis = 'incomplete chunk'
    else:
        flush_period = _flush_period(metadata_records)
        if flush_period is not None:
            time_lost, basis = flush_period, 'up to the flush period'
    if basis == 'damaged record':
        estimate = max(0, stats.message_count - len(messages))
    elif time_lost is not None and rate is not None:
        estimate = round(time_lost * rate)
    elif chunk_bytes_per_message:
        # Without times: a rough count from the density of the recovered data.
        estimate = round(lost / chunk_bytes_per_message)
    else:
        estimate = None
    damaged = getattr(used, 'damaged', [])
    if damaged:
        damaged_time = sum(max(0, b - a) for a, b in damaged) * 1e-9
        damaged_estimate = round(damaged_time * rate) if rate is not None else None
    return {
        'truncated': True,
        'damaged_chunks': len(damaged),
        'damaged_time_s': damaged_time if damaged else 0.0,
        'damaged_messages_estimate': damaged_estimate if damaged else 0,
        'file_bytes': size,
        'bytes_lost': lost,
        'messages': len(messages),
        'messages_lost_estimate': estimate,
        'recovered_until_ns': until,
        'time_lost_s': time_lost,
        'time_lost_basis': basis,
        'message_rate_hz': rate,
    }


def describe_salvage(report: dict) -> str:
    """One line on what a salvage read and lost (the report of read_bag(salvage=True) or of
    salvage_file)."""
    if not report.get('truncated') and not report.get('damaged_chunks'):
        return f'complete: {report["messages"]} messages, nothing lost'
    text = f'{report["messages"]} messages read'
    until = report.get('recovered_until_ns')
    if until is not None:
        text += f' until t={until * 1e-9:.3f} s'
    if report.get('damaged_chunks'):
        estimate = report.get('damaged_messages_estimate')
        text += (
            f'; {report["damaged_chunks"]} damaged chunk(s) skipped: '
            f'{report["damaged_time_s"]:.3f} s lost'
            + (f', ~{estimate} messages' if estimate is not None else '')
        )
    time_lost, rate = report.get('time_lost_s'), report.get('message_rate_hz')
    estimate, basis = report.get('messages_lost_estimate'), report.get('time_lost_basis')
    if basis == 'damaged record':
        return text + (
            f'; stopped at a damaged record at byte {report["file_bytes"] - report["bytes_lost"]}'
            f' of {report["file_bytes"]}: lost {time_lost:.3f} s after it, {estimate} messages '
            "(the file's summary statistics)"
        )
    if not report.get('truncated'):
        return text + '; the file was finished (footer present)'
    if basis == 'data section complete':
        text += '; no message lost at the end (the file was cut in its summary section)'
    elif time_lost is not None:
        if basis == 'up to the flush period':
            text += f"; lost up to {time_lost:.3f} s after it (the recorder's flush period)"
        else:
            text += f'; lost {time_lost:.3f} s after it (the span of an incomplete chunk)'
        if estimate is not None and rate is not None:
            text += f', ~{estimate} messages at the recorded {rate:.0f} msg/s'
    elif estimate is not None:
        text += f'; lost ~{estimate} messages (estimated from the bytes lost)'
    return text + f'; {report["bytes_lost"]} bytes of an incomplete record dropped'


def _header(path: pathlib.Path):
    """The file's Header record; BagError when the file ends before it is complete."""
    with open(path, 'rb') as f:
        for record, _end in iter_complete_records(f):
            if isinstance(record, Header):
                return record
            break
    raise BagError(
        f'{path}: {os.path.getsize(path)} bytes, cut inside the MCAP header: nothing to salvage'
    )


def _read_stream(path: pathlib.Path, topics) -> Run:
    schemas, channels, messages, metadata_records, used = _scan(path)
    result, channel_topics = {}, {}
    for channel in channels.values():
        schema = schemas.get(channel.schema_id)
        if schema is None or not _selected(channel.topic, topics):
            continue
        result[channel.topic] = TopicData(channel.topic, schema.name, schema=schema)
        channel_topics[channel.id] = channel.topic
    rows = {name: [] for name in result}
    for message in messages:
        topic = channel_topics.get(message.channel_id)
        if topic is not None:
            rows[topic].append((message.log_time, message.publish_time, message.data))
    metadata = {m.name: dict(m.metadata) for m in metadata_records}
    density = (used / len(messages)) if messages else None
    run = Run(path, _finish_or_fail(path, result, rows), metadata)
    run.salvage = _salvage_report(path, messages, used, density, metadata_records)
    return run


def salvage_file(src, dst, *, compression: str = 'zstd') -> dict:
    """Rewrite every complete record of `src` into a valid, indexed MCAP `dst`; the report."""
    from mcap.writer import CompressionType, Writer

    src = _check(src)
    if pathlib.Path(dst).resolve() == src.resolve():
        raise BagError(f'{src}: salvage would overwrite its source; give another output')
    schemas, channels, messages, metadata_records, used = _scan(src)
    header = _header(src)
    header_profile, header_library = header.profile, header.library
    compressions = {'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4}
    with open(dst, 'wb') as out:
        writer = Writer(out, compression=compressions.get(compression, CompressionType.NONE))
        writer.start(profile=header_profile, library=header_library)
        schema_ids = {
            sid: writer.register_schema(s.name, s.encoding, s.data) for sid, s in schemas.items()
        }
        channel_ids = {
            cid: writer.register_channel(
                c.topic, c.message_encoding, schema_ids[c.schema_id], c.metadata
            )
            for cid, c in channels.items()
            if c.schema_id in schema_ids
        }
        for record in metadata_records:
            writer.add_metadata(record.name, record.metadata)
        written = 0
        for message in sorted(messages, key=lambda m: m.log_time):
            if message.channel_id in channel_ids:
                writer.add_message(
                    channel_ids[message.channel_id],
                    message.log_time,
                    message.data,
                    message.publish_time,
                    message.sequence,
                )
                written += 1
        writer.finish()
    report = _salvage_report(
        src, messages, used, used / len(messages) if messages else None, metadata_records
    )
    report['messages'] = written
    report['truncated'] = not has_footer(src)
    return report


# --- streaming columns (long bags) -------------------------------------------------------

STREAM_BATCH = 4096  # messages of one topic converted to columns at a time


class ColumnTopic:
    """One topic read as numeric columns only (no message bytes kept): ``t`` [s],
    ``stamp_ns``, ``log_time_ns`` and the asked-for fields via ``field(path)``, like TopicData.
    """

    def __init__(self, name: str, type_name: str, fields: tuple[str, ...]):
        self.name, self.type, self.fields = name, type_name, fields
        self._parts: dict[str, list[np.ndarray]] = {f: [] for f in (*fields, '_stamp', '_log')}
        self.columns: dict[str, np.ndarray] = {}
        self.stamp_ns = np.zeros(0, np.int64)
        self.log_time_ns = np.zeros(0, np.int64)

    def __len__(self) -> int:
        return len(self.log_time_ns)

    @property
    def t(self) -> np.ndarray:
        return self.stamp_ns * 1e-9

    def field(self, path: str, dtype=float) -> np.ndarray:
        if path not in self.columns:
            raise KeyError(f'{self.name}: field {path!r} was not read (have {self.fields})')
        return self.columns[path].astype(dtype)

    def add_batch(self, schema, batch: list) -> None:
        """batch: [(log_time ns, raw CDR)] of this topic."""
        raws = [r for _, r in batch]
        log = np.fromiter((lt for lt, _ in batch), np.int64, len(batch))
        columns = _batch_columns(self.type, schema, raws, (*self.fields, '_stamp'))
        stamp = columns.pop('_stamp')
        self._parts['_log'].append(log)
        self._parts['_stamp'].append(log if stamp is None else stamp)
        for name, values in columns.items():
            self._parts[name].append(values)

    def finish(self) -> ColumnTopic:
        log = np.concatenate(self._parts.pop('_log')) if self._parts['_log'] else np.zeros(0)
        order = np.argsort(log, kind='stable')
        self.log_time_ns = log.astype(np.int64)[order]
        stamps = self._parts.pop('_stamp')
        self.stamp_ns = (np.concatenate(stamps) if stamps else np.zeros(0, np.int64))[order]
        for name, parts in self._parts.items():
            self.columns[name] = (np.concatenate(parts) if parts else np.zeros(0))[order]
        self._parts = {}
        return self


def _batch_columns(type_name: str, schema, raws: list, fields) -> dict:
    """{field: array} of a batch of CDR messages; '_stamp' is header.stamp [ns] or None."""
    out: dict = {}
    sizes = {len(r) for r in raws}
    layout = None
    if len(sizes) == 1 and schema.encoding == 'ros2msg':
        layout = fixed_layout(type_name, schema.data.decode(), raws[0])
    if layout is not None:
        matrix = np.frombuffer(b''.join(raws), np.uint8).reshape(len(raws), sizes.pop())

        def column(path):
            offset, ftype = layout[path]
            return np.ascontiguousarray(matrix[:, offset : offset + ftype.itemsize]).view(ftype)

        for name in fields:
            if name == '_stamp':
                if 'header.stamp.sec' in layout:
                    sec = column('header.stamp.sec').ravel().astype(np.int64)
                    out[name] = sec * 1_000_000_000 + column('header.stamp.nanosec').ravel()
                else:
                    out[name] = None
            elif name in layout:
                out[name] = column(name).ravel().astype(float)
            else:
                raise BagError(f'{type_name} has no field {name!r}')
        return out
    decoder = DecoderFactory().decoder_for('cdr', schema)
    messages = [decoder(r) for r in raws]
    for name in fields:
        if name == '_stamp':
            stamps = [_stamp_ns(m) for m in messages]
            out[name] = None if stamps[0] is None else np.array(stamps, np.int64)
            continue
        parts = name.split('.')

        def get(msg, parts=parts):
            for part in parts:
                msg = getattr(msg, part)
            return msg

        out[name] = np.fromiter((float(get(m)) for m in messages), float, len(messages))
    return out


def read_columns(
    path, wanted: dict[str, tuple[str, ...]], *, start: float | None = None, end=None
) -> Run:
    """Stream a finished bag into numeric columns: ``wanted`` maps topics (absolute or
    relative tails) to the fields to keep; ``start``/``end`` [s of log time] pick a window
    through the chunk index (chunks outside it are not read). Memory: the columns (8 bytes a
    field a message) plus one chunk and one batch of messages, whatever the bag's length."""
    path = _check(path)
    if not has_footer(path):
        raise BagError(
            f'{path}: truncated (no MCAP footer); use --salvage to read every complete message'
        )
    try:
        with open(path, 'rb') as f:
            reader = make_reader(f)
            summary = reader.get_summary()
            if summary is None:
                raise BagError(f'{path}: no summary section; use --salvage')
            topics: dict[str, ColumnTopic] = {}
            schemas = {}
            for channel in summary.channels.values():
                for key, fields in wanted.items():
                    if _selected(channel.topic, [key]) and channel.schema_id in summary.schemas:
                        schema = summary.schemas[channel.schema_id]
                        topics[channel.topic] = ColumnTopic(channel.topic, schema.name, fields)
                        schemas[channel.topic] = schema
            batches = {name: [] for name in topics}
            if topics:
                kwargs = {}
                if start is not None:
                    kwargs['starting_at'] = max(0, int(start * 1e9))
                if end is not None:
                    kwargs['ending_at'] = max(0, int(end * 1e9))
                for _schema, channel, message in reader.iter_messages(
                    topics=list(topics), log_time_order=False, **kwargs
                ):
                    batch = batches[channel.topic]
                    batch.append((message.log_time, message.data))
                    if len(batch) >= STREAM_BATCH:
                        topics[channel.topic].add_batch(schemas[channel.topic], batch)
                        batch.clear()
                for name, batch in batches.items():
                    if batch:
                        topics[name].add_batch(schemas[name], batch)
            metadata = {r.name: dict(r.metadata) for r in reader.iter_metadata()}
    except McapError as error:
        raise BagError(f'{path}: unreadable MCAP ({error}); try --salvage') from error
    return Run(path, {n: t.finish() for n, t in topics.items()}, metadata)
