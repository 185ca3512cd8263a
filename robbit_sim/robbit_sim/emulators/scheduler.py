"""Time-ordered output of an emulator core: bytes and callbacks that fall due later.

Keeps the cores pure: they schedule at ``now + delay`` and the pty server (or a test)
collects what is due with :meth:`Scheduler.pop_due`.  ``baud`` optionally paces the
emulator's own transmissions at 10 bits per byte (8N1), so that its half of the wire time is
realistic even on a pty, which does not throttle.
"""

from __future__ import annotations

from collections.abc import Callable


class Scheduler:
    def __init__(self, baud: int | None = None) -> None:
        self.baud = baud
        self._items: list[tuple[float, int, bytes | Callable[[], None]]] = []
        self._order = 0
        self._tx_free = 0.0

    def send(self, data: bytes, at: float) -> float:
        """Queue ``data`` for transmission at ``at`` (after earlier bytes); returns its end."""
        start = max(at, self._tx_free)
        end = start + (len(data) * 10.0 / self.baud if self.baud else 0.0)
        self._tx_free = end
        self._push(end, data)
        return end

    def call(self, func: Callable[[], None], at: float) -> None:
        self._push(at, func)

    def _push(self, at: float, item) -> None:
        self._order += 1
        self._items.append((at, self._order, item))
        self._items.sort(key=lambda entry: (entry[0], entry[1]))

    def pop_due(self, now: float) -> bytes:
        """Run the due callbacks and return the due bytes, in order."""
        out = bytearray()
        while self._items and self._items[0][0] <= now:
            _, _, item = self._items.pop(0)
            if callable(item):
                item()
            else:
                out += item
        return bytes(out)

    def next_due(self) -> float | None:
        return self._items[0][0] if self._items else None

    def clear_bytes(self) -> None:
        """Forget bytes not yet sent (a resynchronised link); callbacks stay."""
        self._items = [entry for entry in self._items if callable(entry[2])]
        self._tx_free = 0.0
