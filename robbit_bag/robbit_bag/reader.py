"""Read Robbit bags (rosbag2-convention MCAP) into per-topic arrays; salvage truncated files.

ROS-free: decoding uses the definitions embedded in the file (mcap_ros2's ``DecoderFactory``),
so no ROS install or typestore is needed.

- ``read_bag(path, topics=None)`` reads a finished bag (footer, summary, indexes) in log-time
  order and raises ``BagError`` with a hint for a truncated one (a recorder killed mid-run).
- ``read_bag(path, salvage=True)`` reads every complete record of a truncated file with the
  non-seeking stream reader and says how much was lost (docs/analysis.md).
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

from mcap.data_stream import ReadDataStream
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


def cdr_layout(type_name: str, schema_text: str, sample: bytes):
    """(layout, guards) of a CDR message laid out like `sample`, or None.

    layout: {field path: (offset, dtype)} of every scalar field; guards: [(offset, bytes)]
    that another message must share with `sample` (the encapsulation header and the length
    of every string) for the layout to hold for it too, besides the same size. Only for
    messages of scalars and strings (no arrays, sequences, bounded or wide strings). CDR
    aligns each primitive to its size, counted from the end of the 4-byte encapsulation header.
    """
    types = parse_ros2msg(type_name, schema_text)
    if len(sample) < 4 or not sample[1] & 1:
        return None  # big-endian or empty: use the decoder
    layout, guards = {}, [(0, bytes(sample[:2]))]
    pos = 4

    def walk(tname: str, prefix: str) -> bool:
        nonlocal pos
        package = tname.split('/')[0]
        for ftype, fname in types[tname]:
            if '[' in ftype or '<' in ftype:
                return False  # arrays, sequences, bounded strings
            if ftype in ('string', 'wstring'):
                pos = 4 + (-(-(pos - 4) // 4)) * 4
                if ftype == 'wstring' or pos + 4 > len(sample):
                    return False
                guards.append((pos, bytes(sample[pos : pos + 4])))
                pos += 4 + int.from_bytes(sample[pos : pos + 4], 'little')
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
    return layout, guards


def fixed_layout(type_name: str, schema_text: str, sample: bytes):
    """{field path: (offset, dtype)} of a CDR message laid out like `sample`, or None.

    Only for messages of scalar fields plus at most one string (e.g. header.frame_id): then
    every message of the same length has the same offsets, and fields are read for all
    messages at once with numpy.
    """
    found = cdr_layout(type_name, schema_text, sample)
    if found is None or len(found[1]) > 2:  # the header guard plus at most one string
        return None
    return found[0]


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
#
# A bag is read chunk by chunk through its chunk and message indexes, and each wanted field is
# gathered with numpy straight from the decompressed chunk into a growing column: no Python
# object per message. (mcap's SeekingReader.iter_messages(log_time_order=False) queues every
# message of the file before it yields the first: 3 GB for an hour's bag.)

_OP_MESSAGE, _OP_MESSAGE_INDEX = 0x05, 0x07
_MESSAGE_PREFIX = 1 + 8 + 2 + 4 + 8 + 8  # opcode, length, channel, sequence, log, publish


class _Growing:
    """A 1-D numpy array appended to in blocks; capacity doubles (np.empty: the untouched
    tail of a generous first capacity costs no resident memory)."""

    def __init__(self, dtype, capacity: int = 0):
        self.data = np.empty(max(capacity, 1024), dtype)
        self.n = 0

    def extend(self, values: np.ndarray) -> None:
        end = self.n + len(values)
        if end > len(self.data):
            grown = np.empty(max(end, 2 * len(self.data)), self.data.dtype)
            grown[: self.n] = self.data[: self.n]
            self.data = grown
        self.data[self.n : end] = values
        self.n = end

    def array(self) -> np.ndarray:
        return self.data if self.n == len(self.data) else self.data[: self.n].copy()


class ColumnTopic:
    """One topic read as numeric columns only (no message bytes kept): ``t`` [s],
    ``stamp_ns``, ``log_time_ns`` and the asked-for fields via ``field(path)``, like TopicData.
    """

    def __init__(self, name: str, type_name: str, fields: tuple[str, ...], schema, capacity=0):
        self.name, self.type, self.fields, self.schema = name, type_name, fields, schema
        self._log = _Growing(np.int64, capacity)
        self._stamp = _Growing(np.int64, capacity)
        self._columns = {f: _Growing(float, capacity) for f in fields}
        self._layouts: dict[int, tuple | None] = {}  # by message size
        self._decoder = None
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
        return self.columns[path].astype(dtype, copy=False)

    def _layout(self, sample: bytes):
        size = len(sample)
        if size not in self._layouts:
            found = None
            if self.schema.encoding == 'ros2msg':
                found = cdr_layout(self.type, self.schema.data.decode(), sample)
            if found is not None:
                missing = [f for f in self.fields if f not in found[0]]
                if missing:
                    raise BagError(f'{self.type} has no field {missing[0]!r}')
            self._layouts[size] = found
        return self._layouts[size]

    def add_chunk(self, buf: np.ndarray, offsets: np.ndarray, log: np.ndarray) -> None:
        """Append the messages at `offsets` (record starts) of a decompressed chunk `buf`
        (uint8), whose log times [ns] are `log`."""
        n = len(offsets)
        if not n:
            return
        lengths = _gather(buf, offsets + 1, np.dtype('<u8')).astype(np.int64)
        start, size = offsets + _MESSAGE_PREFIX, lengths - (_MESSAGE_PREFIX - 9)
        if (size < 0).any() or (start + size > len(buf)).any():
            raise McapError(f'{self.name}: a message index points outside its chunk')
        s0 = int(start[0])
        found = self._layout(buf[s0 : s0 + int(size[0])].tobytes())
        fast = np.zeros(n, bool)
        if found is not None:
            layout, guards = found
            fast = size == size[0]
            for offset, expected in guards:
                got = buf[start[:, None] + np.arange(offset, offset + len(expected))]
                fast &= (got == np.frombuffer(expected, np.uint8)).all(axis=1)
        columns = {name: np.empty(n) for name in self.fields}
        stamp = log.copy()
        if fast.any():
            picked = start[fast]
            for name in self.fields:
                offset, dtype = layout[name]
                columns[name][fast] = _gather(buf, picked + offset, dtype)
            if 'header.stamp.sec' in layout or 'clock.sec' in layout:
                prefix = 'header.stamp.' if 'header.stamp.sec' in layout else 'clock.'
                sec = _gather(buf, picked + layout[prefix + 'sec'][0], layout[prefix + 'sec'][1])
                nsec = layout[prefix + 'nanosec']
                stamp[fast] = sec.astype(np.int64) * 1_000_000_000 + _gather(
                    buf, picked + nsec[0], nsec[1]
                )
        for i in np.flatnonzero(~fast):  # another layout (other string lengths): decode
            if self._decoder is None:
                self._decoder = DecoderFactory().decoder_for('cdr', self.schema)
            msg = self._decoder(buf[start[i] : start[i] + size[i]].tobytes())
            for name in self.fields:
                value = msg
                for part in name.split('.'):
                    value = getattr(value, part)
                columns[name][i] = float(value)
            ns = _stamp_ns(msg)
            if ns is not None:
                stamp[i] = ns
        self._log.extend(log)
        self._stamp.extend(stamp)
        for name, values in columns.items():
            self._columns[name].extend(values)

    def finish(self) -> ColumnTopic:
        log = self._log.array()
        self._log = None
        order = None
        if len(log) > 1 and (np.diff(log) < 0).any():  # chunks overlap in time
            order = np.argsort(log, kind='stable')
            log = log[order]
        self.log_time_ns = log
        self.stamp_ns = self._stamp.array() if order is None else self._stamp.array()[order]
        self._stamp = None
        for name in self.fields:
            values = self._columns.pop(name).array()
            self.columns[name] = values if order is None else values[order]
        return self


def _gather(buf: np.ndarray, at: np.ndarray, dtype: np.dtype) -> np.ndarray:
    """The `dtype` value at each byte offset `at` of `buf` (uint8), as an array."""
    dtype = np.dtype(dtype)
    raw = buf[at[:, None] + np.arange(dtype.itemsize)]
    return raw.view(dtype).ravel()


def _decompress(chunk: Chunk) -> bytes:
    if chunk.compression == 'zstd':
        import zstandard

        return zstandard.ZstdDecompressor().decompress(
            chunk.data, max_output_size=chunk.uncompressed_size
        )
    if chunk.compression == 'lz4':
        import lz4.frame

        return lz4.frame.decompress(chunk.data)
    if chunk.compression:
        raise McapError(f'unsupported chunk compression {chunk.compression!r}')
    return chunk.data


def _message_indexes(block: bytes, base: int, wanted: dict[int, int]):
    """{channel id: (log times, record offsets)} from a chunk's message index records
    (`block` read from file offset `base`; `wanted` maps channel ids to their index offsets)."""
    out = {}
    for channel_id, offset in wanted.items():
        at = offset - base
        if block[at] != _OP_MESSAGE_INDEX:
            raise McapError(f'no message index at offset {offset}')
        count = int.from_bytes(block[at + 11 : at + 15], 'little') // 16
        pairs = np.frombuffer(block, '<u8', 2 * count, at + 15).reshape(count, 2)
        out[channel_id] = (pairs[:, 0].astype(np.int64), pairs[:, 1].astype(np.int64))
    return out


def _walk_chunk(buf: np.ndarray, channel_ids) -> dict:
    """{channel id: (log times, record offsets)} by walking a chunk's records (a chunk
    without message indexes)."""
    data = buf.tobytes()
    found: dict[int, tuple[list, list]] = {c: ([], []) for c in channel_ids}
    pos = 0
    while pos + 9 <= len(data):
        length = int.from_bytes(data[pos + 1 : pos + 9], 'little')
        if data[pos] == _OP_MESSAGE:
            channel = int.from_bytes(data[pos + 9 : pos + 11], 'little')
            if channel in found:
                found[channel][0].append(int.from_bytes(data[pos + 15 : pos + 23], 'little'))
                found[channel][1].append(pos)
        pos += 9 + length
    return {c: (np.array(t, np.int64), np.array(o, np.int64)) for c, (t, o) in found.items()}


def _chunks(path, f, summary, by_channel, lo: int, hi: int):
    """(decompressed chunk as uint8, {channel id: (log times, record offsets)}) of every chunk
    that may hold a wanted channel between lo and hi [ns]; one chunk in memory at a time."""
    if not by_channel:
        return
    if not summary.chunk_indexes:  # no chunk index: read the file through
        f.seek(0)
        for record in StreamReader(f, emit_chunks=True).records:
            if isinstance(record, Message):
                raise BagError(f'{path}: messages outside chunks; use --salvage')
            if isinstance(record, Chunk) and lo <= record.message_end_time:
                if record.message_start_time > hi:
                    continue
                buf = np.frombuffer(_decompress(record), np.uint8)
                yield buf, _walk_chunk(buf, by_channel)
        return
    for index in summary.chunk_indexes:
        if index.message_end_time < lo or index.message_start_time > hi:
            continue
        offsets = {c: o for c, o in index.message_index_offsets.items() if c in by_channel}
        if index.message_index_length and not offsets:
            continue  # none of the wanted channels in this chunk
        f.seek(index.chunk_start_offset + 1 + 8)
        buf = np.frombuffer(_decompress(Chunk.read(ReadDataStream(f))), np.uint8)
        if index.message_index_length:
            base = index.chunk_start_offset + index.chunk_length
            f.seek(base)
            yield buf, _message_indexes(f.read(index.message_index_length), base, offsets)
        else:
            yield buf, _walk_chunk(buf, by_channel)


def read_columns(
    path, wanted: dict[str, tuple[str, ...]], *, start: float | None = None, end=None
) -> Run:
    """Stream a finished bag into numeric columns: ``wanted`` maps topics (absolute or
    relative tails) to the fields to keep; ``start``/``end`` [s of log time] pick a window
    through the chunk index (chunks outside it are not read). Memory: the columns (8 bytes a
    field a message, plus log time and stamp) and one chunk, whatever the bag's length."""
    path = _check(path)
    if not has_footer(path):
        raise BagError(
            f'{path}: truncated (no MCAP footer); use --salvage to read every complete message'
        )
    lo = -1 if start is None else max(0, int(start * 1e9))
    hi = np.iinfo(np.int64).max if end is None else max(0, int(end * 1e9))
    try:
        with open(path, 'rb') as f:
            reader = make_reader(f)
            summary = reader.get_summary()
            if summary is None:
                raise BagError(f'{path}: no summary section; use --salvage')
            counts = summary.statistics.channel_message_counts if summary.statistics else {}
            topics: dict[str, ColumnTopic] = {}
            by_channel: dict[int, ColumnTopic] = {}
            for channel in summary.channels.values():
                for key, fields in wanted.items():
                    if _selected(channel.topic, [key]) and channel.schema_id in summary.schemas:
                        topic = topics.get(channel.topic)
                        if topic is None:
                            schema = summary.schemas[channel.schema_id]
                            topic = ColumnTopic(
                                channel.topic,
                                schema.name,
                                fields,
                                schema,
                                counts.get(channel.id, 0),
                            )
                            topics[channel.topic] = topic
                        by_channel[channel.id] = topic
            for buf, found in _chunks(path, f, summary, by_channel, lo, hi):
                for channel_id, (log, at) in found.items():
                    keep = (log >= lo) & (log <= hi)
                    if not keep.all():
                        log, at = log[keep], at[keep]
                    by_channel[channel_id].add_chunk(buf, at, log)
            metadata = {r.name: dict(r.metadata) for r in reader.iter_metadata()}
    except McapError as error:
        raise BagError(f'{path}: unreadable MCAP ({error}); try --salvage') from error
    return Run(path, {n: t.finish() for n, t in topics.items()}, metadata)
