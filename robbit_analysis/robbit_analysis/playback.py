"""The player's timeline and message stream, ROS-free: what ``replay`` (robbit_analysis.replay)
paces and publishes.

``PlaybackClock`` maps bag time (log time, ns) to wall time (a monotonic clock, s) at a rate,
and can pause, resume, change rate and jump (a seek) without a jump of its own: each change
re-anchors it at the current bag time. ``BagStream`` yields a bag's messages (one MCAP file or a
bag directory, files merged in log-time order) from a start time, and starts again from any
other time for a seek.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
import heapq
import math
import time

from mcap.reader import make_reader

from robbit_bag.bag import files_of


class PlaybackClock:
    """Bag time [ns] from wall time [s]: ``bag = anchor_bag + (wall - anchor_wall) * rate``."""

    def __init__(
        self,
        start_ns: int,
        rate: float = 1.0,
        paused: bool = False,
        now: Callable[[], float] = time.monotonic,
    ) -> None:
        if not (math.isfinite(rate) and rate > 0):
            raise ValueError(f'rate must be > 0, got {rate}')
        self._now = now
        self.rate = float(rate)
        self.paused = paused
        self._anchor_wall = now()
        self._anchor_bag = int(start_ns)

    def bag_now(self) -> int:
        if self.paused:
            return self._anchor_bag
        return self._anchor_bag + round((self._now() - self._anchor_wall) * 1e9 * self.rate)

    def _reanchor(self, bag_ns: int | None = None) -> None:
        self._anchor_bag = self.bag_now() if bag_ns is None else int(bag_ns)
        self._anchor_wall = self._now()

    def set_rate(self, rate: float) -> bool:
        if not (math.isfinite(rate) and rate > 0):
            return False
        self._reanchor()
        self.rate = float(rate)
        return True

    def pause(self) -> None:
        if not self.paused:
            self._reanchor()
            self.paused = True

    def resume(self) -> None:
        if self.paused:
            self._anchor_wall = self._now()
            self.paused = False

    def jump(self, bag_ns: int) -> None:
        """Continue from ``bag_ns`` (a seek, the start of a loop, a message played by hand)."""
        self._reanchor(bag_ns)

    def wait_for(self, bag_ns: int) -> float:
        """Wall seconds until the clock reaches ``bag_ns`` (inf while paused, <= 0 if past)."""
        if self.paused:
            return math.inf
        return (bag_ns - self.bag_now()) * 1e-9 / self.rate


class BagStream:
    """A bag's messages in log-time order, as (log_time, channel, message), from any time."""

    def __init__(self, path, keep: Callable[[object], bool] = lambda channel: True) -> None:
        self.files = files_of(path)
        self.keep = keep
        self.start_ns, self.end_ns = None, None
        self.channels = {}  # (file index, channel id) -> (channel, schema)
        for index, f in enumerate(self.files):
            with open(f, 'rb') as handle:
                summary = make_reader(handle).get_summary()
            stats = summary.statistics if summary is not None else None
            if stats is not None and stats.message_count:
                self.start_ns = (
                    stats.message_start_time
                    if self.start_ns is None
                    else min(self.start_ns, stats.message_start_time)
                )
                self.end_ns = max(self.end_ns or 0, stats.message_end_time)
            for channel in summary.channels.values() if summary is not None else ():
                self.channels[(index, channel.id)] = (channel, summary.schemas[channel.schema_id])
        if self.start_ns is None:
            self.start_ns = self.end_ns = 0

    def messages(self, from_ns: int, until_ns: int | None = None) -> Iterator[tuple]:
        """(log_time, channel, message) with from_ns <= log_time (<= until_ns), in order."""
        handles = [open(f, 'rb') for f in self.files]  # noqa: SIM115 - closed below
        try:
            streams = []
            for index, handle in enumerate(handles):
                reader = make_reader(handle)
                streams.append(
                    (m.log_time, index, c, m)
                    for _s, c, m in reader.iter_messages(starting_at=from_ns, ending_at=until_ns)
                    if self.keep(c)
                )
            for log_time, _index, channel, message in heapq.merge(
                *streams, key=lambda item: (item[0], item[1])
            ):
                yield log_time, channel, message
        finally:
            for handle in handles:
                handle.close()
