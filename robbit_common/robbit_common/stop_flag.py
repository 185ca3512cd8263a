"""A stop request set from a signal handler, for the processes that take SIGINT/SIGTERM themselves.

Not a ``threading.Event``: its ``set()`` takes a lock, and Python runs a handler between two
bytecodes of whatever the main thread is doing, which may be the handler before it, still
inside ``set()``. The stack sends SIGINT twice to a child it stops (a second one when the first
has not ended it yet), and sim_node hung for good in exactly that way, one stop in ~20, until
the stack killed it after 10 s (gdb: the main thread waiting on the Event's lock inside a
nested handler). Assigning an attribute takes no lock and is atomic under the GIL.
"""

from __future__ import annotations

import signal

# SIGHUP too: a closed terminal (or a supervisor gone, robbit_common.supervision) is a clean stop
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


class StopFlag:
    """``set()`` from a handler or anywhere, ``is_set()`` to poll; ``signum``: the first signal."""

    __slots__ = ('_set', 'signum')

    def __init__(self) -> None:
        self._set = False
        self.signum: int | None = None

    def set(self) -> None:
        self._set = True

    def is_set(self) -> bool:
        return self._set

    def handler(self, signum, _frame) -> None:
        if self.signum is None:
            self.signum = signum
        self._set = True


def stop_on_signals(flag: StopFlag | None = None, signals=STOP_SIGNALS) -> StopFlag:
    """Install a handler for ``signals`` that only sets ``flag`` (a new one by default)."""
    flag = StopFlag() if flag is None else flag
    for signum in signals:
        signal.signal(signum, flag.handler)
    return flag
