"""A recording as a rosbag2 bag directory, split by size, by duration or on request; the snapshot
cache. ROS-free, beside ``robbit_bag.writer`` (one file) and ``robbit_bag.layout`` (the layout).

``SplitBagWriter`` has the interface of ``McapBagWriter`` (add_topic, write, add_metadata,
flush, counts, close) and writes ``<dir>/<stem>_0.mcap``, ``_1``, ... as rosbag2's
``SequentialWriter`` does:

- by duration: before a message whose log time is ``max_bag_duration`` or more after the first
  message of the current file, that file is closed and the next opened, so each message is in
  exactly one file and the files' time ranges follow each other;
- by size: when a flush leaves the current file at ``max_bag_size`` bytes or more (the size is
  known at chunk boundaries, so a file ends up to one flush period of data past the limit);
- on ``split()`` (the recorder's ``~/split_bagfile`` service, a snapshot).

Every file is a complete MCAP bag on its own: the topics are registered again in each, the
metadata records marked ``every_file`` (the recorder's ``robbit`` record with the run's
parameters) are repeated, and each ends with its own ``rosbag2`` record. ``metadata.yaml`` is
rewritten at each split and at the end; it lists the file being written too, so a crash leaves a
directory whose yaml names every file (``robbit-bag reindex`` / ``recover`` repair the rest).

``SnapshotCache`` is the ring buffer of snapshot mode: the last ``max_cache_duration`` s (of log
time) and at most ``max_cache_size`` bytes of messages, written out by ``SplitBagWriter.snapshot``.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping, Sequence
import pathlib
import shutil
import threading

from robbit_bag.layout import directory_metadata, file_name, write_metadata
from robbit_bag.writer import McapBagWriter


class SplitBagWriter:
    """Raw CDR messages in, a rosbag2 bag directory of MCAP files out. Thread safe.

    :param directory: the bag directory (created; it must not exist unless ``overwrite``).
    :param max_bag_size: bytes of a file after which the next file starts (0: no limit).
    :param max_bag_duration: seconds of log time per file (0: no limit).
    Other keyword arguments go to each file's ``McapBagWriter``.
    """

    def __init__(
        self,
        directory,
        *,
        max_bag_size: int = 0,
        max_bag_duration: float = 0.0,
        overwrite: bool = False,
        **file_options,
    ) -> None:
        if max_bag_size < 0 or max_bag_duration < 0:
            raise ValueError('max_bag_size and max_bag_duration must be >= 0')
        self.path = pathlib.Path(directory)
        if self.path.exists():
            if not overwrite:
                raise FileExistsError(f'{self.path} exists (set overwrite to replace it)')
            if self.path.is_dir():
                shutil.rmtree(self.path)
            else:
                self.path.unlink()
        self.path.mkdir(parents=True)
        self.stem = self.path.name
        self.max_bag_size = int(max_bag_size)
        self.max_bag_duration_ns = round(max_bag_duration * 1e9)
        self.compression = file_options.get('compression', 'zstd')
        self._options = file_options
        self._lock = threading.RLock()
        self._topic_args: dict[str, tuple] = {}  # name -> add_topic arguments, for each file
        self._every_file: list[tuple[str, dict]] = []
        self.topics: dict[str, dict] = {}  # name -> {type, qos, hash, count over every file}
        self.files: list[dict] = []  # closed files: path, start_ns, end_ns, count
        self.start_ns: int | None = None
        self.end_ns: int | None = None
        self.custom_data: dict[str, str] = {}
        self.closed = False
        self._file_start: int | None = None  # log time of the current file's first message
        self._current = self._open(0)

    # -- files --------------------------------------------------------------------------------

    @property
    def current_path(self) -> pathlib.Path:
        return self._current.path

    def _open(self, index: int) -> McapBagWriter:
        writer = McapBagWriter(self.path / file_name(self.stem, index), **self._options)
        for name, (type_name, offers, type_hash, definition) in self._topic_args.items():
            writer.add_topic(name, type_name, offers, type_hash, definition)
        for name, data in self._every_file:
            writer.add_metadata(name, data)
        self._file_start = None
        return writer

    def _file_record(self, writer: McapBagWriter) -> dict:
        count = sum(writer.counts().values())
        return {
            'path': writer.path.name,
            'start_ns': writer.start_ns or 0,
            'end_ns': writer.end_ns or 0,
            'count': count,
        }

    def _metadata(self) -> dict:
        files = [*self.files]
        if not self.closed:
            files.append(self._file_record(self._current))
        return directory_metadata(files, self.topics.values(), custom_data=self.custom_data)

    def split(self) -> pathlib.Path:
        """Close the current file and start the next; returns the path of the file closed."""
        with self._lock:
            if self.closed:
                raise ValueError(f'{self.path}: the bag is closed')
            done = self._current
            done.close(custom_data=self.custom_data)
            self.files.append(self._file_record(done))
            self._current = self._open(len(self.files))
            write_metadata(self.path, self._metadata())
            return done.path

    # -- the McapBagWriter interface ----------------------------------------------------------

    def add_topic(
        self,
        name: str,
        type_name: str,
        offered_qos: Sequence[Mapping] = (),
        topic_type_hash: str | None = None,
        definition: str | None = None,
    ) -> int:
        with self._lock:
            channel = self._current.add_topic(
                name, type_name, offered_qos, topic_type_hash, definition
            )
            if name not in self._topic_args:
                registered = self._current.topics[name]
                self._topic_args[name] = (
                    type_name,
                    list(offered_qos),
                    registered['type_hash'],
                    definition,
                )
                self.topics[name] = {
                    'name': name,
                    'type': type_name,
                    'offered_qos_profiles': [dict(p) for p in offered_qos],
                    'type_hash': registered['type_hash'],
                    'count': 0,
                }
            return channel

    def write(
        self,
        name: str,
        data: bytes,
        log_time: int,
        publish_time: int | None = None,
        sequence: int = 0,
    ) -> None:
        with self._lock:
            start = self._file_start
            if start is None:
                self._file_start = log_time
            elif self.max_bag_duration_ns and log_time - start >= self.max_bag_duration_ns:
                self.split()
                self._file_start = log_time
            self._current.write(name, data, log_time, publish_time, sequence)
            self.topics[name]['count'] += 1
            if self.start_ns is None or log_time < self.start_ns:
                self.start_ns = log_time
            if self.end_ns is None or log_time > self.end_ns:
                self.end_ns = log_time

    def add_metadata(self, name: str, data: Mapping[str, str], every_file: bool = False) -> None:
        """A metadata record in the current file; ``every_file``: in each file from now on."""
        with self._lock:
            self._current.add_metadata(name, data)
            if every_file:
                self._every_file.append((name, {str(k): str(v) for k, v in data.items()}))

    def flush(self) -> None:
        """Flush the current file; start the next once it has reached ``max_bag_size``."""
        with self._lock:
            if self.closed:
                return
            self._current.flush()
            if (
                self.max_bag_size
                and self._current.counts()
                and self._current._file.tell() >= self.max_bag_size
            ):
                self.split()

    def counts(self) -> dict[str, int]:
        with self._lock:
            return {name: t['count'] for name, t in self.topics.items()}

    def close(
        self, custom_data: Mapping[str, str] | None = None, drop_empty_last: bool = False
    ) -> None:
        """Finish the current file and write the final ``metadata.yaml``. Idempotent.

        drop_empty_last: remove the current file when it holds no message and an earlier one
        exists (snapshot mode: the file opened after the last snapshot)."""
        with self._lock:
            if self.closed:
                return
            if custom_data:
                self.custom_data.update({str(k): str(v) for k, v in custom_data.items()})
            self._current.close(custom_data=self.custom_data)
            if drop_empty_last and self.files and not sum(self._current.counts().values()):
                self._current.path.unlink()
            else:
                self.files.append(self._file_record(self._current))
            self.closed = True
            write_metadata(self.path, self._metadata())

    # -- snapshot mode ------------------------------------------------------------------------

    def snapshot(
        self, cache: SnapshotCache, now_ns: int | None = None
    ) -> tuple[pathlib.Path, int]:
        """Write what ``cache`` holds (the window ending at ``now_ns``) into the current file and
        close it; returns (the snapshot's file, messages written)."""
        with self._lock:
            messages = cache.take(now_ns)
            for name, data, log_time, publish_time, sequence in messages:
                self._current.write(name, data, log_time, publish_time, sequence)
                self.topics[name]['count'] += 1
                if self.start_ns is None or log_time < self.start_ns:
                    self.start_ns = log_time
                if self.end_ns is None or log_time > self.end_ns:
                    self.end_ns = log_time
            return self.split(), len(messages)


class SnapshotCache:
    """The last messages, for snapshot mode: at most ``max_bytes`` of payload and (when
    ``max_duration`` > 0) only those whose publish time is within ``max_duration`` s of the
    newest (or of the snapshot's time).

    The window is on the publish time: the recorder's is the header stamp, when the sample was
    taken (the log time for a type without one); a log time is the clock when the message was
    taken, up to a poll period later. Entries are (topic, data, log_time, publish_time,
    sequence), in arrival order (a topic's stamps are in time order)."""

    def __init__(self, max_bytes: int = 100 * 1024 * 1024, max_duration: float = 0.0) -> None:
        if max_bytes <= 0 and max_duration <= 0:
            raise ValueError('a snapshot cache needs max_cache_size or max_cache_duration > 0')
        self.max_bytes = int(max_bytes) if max_bytes > 0 else None
        self.max_duration_ns = round(max_duration * 1e9) if max_duration > 0 else None
        self._entries: deque = deque()
        self.bytes = 0
        self.newest_ns: int | None = None
        self.dropped = 0  # messages that aged or were pushed out of the cache

    def __len__(self) -> int:
        return len(self._entries)

    def add(self, name: str, data, log_time: int, publish_time: int, sequence: int) -> None:
        self._entries.append((name, data, log_time, publish_time, sequence))
        self.bytes += len(data)
        if self.newest_ns is None or publish_time > self.newest_ns:
            self.newest_ns = publish_time
        if (self.max_bytes is not None and self.bytes > self.max_bytes) or (
            self.max_duration_ns is not None
            and self._entries[0][3] < self.newest_ns - self.max_duration_ns
        ):
            self.trim()

    def trim(self, now_ns: int | None = None) -> None:
        """Drop the oldest entries beyond the limits (the window ends at ``now_ns`` if given).

        From the front only (cheap per message); topics interleave in arrival order, so an
        entry a little older than the front may stay until take() filters exactly."""
        entries = self._entries
        limit = self.max_bytes
        while entries and limit is not None and self.bytes > limit:
            self.bytes -= len(entries.popleft()[1])
            self.dropped += 1
        newest = self.newest_ns if now_ns is None else max(now_ns, self.newest_ns or now_ns)
        if self.max_duration_ns is not None and newest is not None:
            oldest = newest - self.max_duration_ns
            while entries and entries[0][3] < oldest:
                self.bytes -= len(entries.popleft()[1])
                self.dropped += 1

    def take(self, now_ns: int | None = None) -> list:
        """Everything in the window ending at ``now_ns`` (default: the newest message); the
        cache is empty after it."""
        self.trim(now_ns)
        taken = list(self._entries)
        if self.max_duration_ns is not None and taken:
            newest = self.newest_ns if now_ns is None else max(now_ns, self.newest_ns)
            oldest = newest - self.max_duration_ns
            kept = [e for e in taken if e[3] >= oldest]
            self.dropped += len(taken) - len(kept)
            taken = kept
        self._entries.clear()
        self.bytes = 0
        return taken
