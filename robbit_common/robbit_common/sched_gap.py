"""The largest gap in a process's own scheduling, measured from inside it (ROS-free).

When a control-path node trips, the run must say whether the host failed it (the vCPU was
descheduled: the hypervisor's steal; a SIGSTOP; a busy CPU) or the code did. Neither
/proc/<pid>/schedstat (run-queue waits, summed) nor the guest's steal counter (per CPU, not
per process) gives the longest time a process could not run. A thread of the process that
sleeps ``tick`` s at a time does: each wake-up that comes later than asked is time the process
was not scheduled (or not given the GIL), and the largest such delay is the figure. 200 wake-ups
a second cost a few µs each; the thread takes the priority and CPU of the process (the stack
moves every thread).

``GapWatch(tick=0.005).start()``; ``arm()`` when the node's data starts to flow (its first
sample: start-up, imports and discovery are not the run), ``disarm()`` when it starts to go
(a shutdown waits for acknowledgements holding the GIL); ``values()`` -> ``{'sched gap max
[ms]': ..., 'sched gaps > 10 ms': n}`` for the node's diagnostics (robbit_common.diagnostics),
over the armed time. The figure is accurate to about one tick: a stall that ends before the
thread's next wake-up is due is partly hidden.
"""

from __future__ import annotations

import threading
import time

GAP_KEY = 'sched gap max [ms]'
COUNT_KEY = 'sched gaps > 10 ms'
COUNTED_GAP = 0.010  # [s] gaps longer than this are counted


class GapWatch:
    """A daemon thread measuring how late its wake-ups come."""

    def __init__(self, tick: float = 0.005, name: str = 'robbit-sched-gap') -> None:
        if not tick > 0.0:
            raise ValueError(f'tick must be positive: {tick}')
        self.tick = tick
        self.max_gap = 0.0  # [s] the largest delay of a wake-up while armed
        self.gaps = 0  # delays longer than COUNTED_GAP while armed
        self.armed = False
        self._armed_at = 0.0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def start(self) -> GapWatch:
        self._thread.start()
        return self

    def stop(self) -> None:
        self.armed = False
        self._stop.set()

    def arm(self) -> None:
        """Count from now (a wake-up already under way when armed is not counted)."""
        self._armed_at = time.monotonic()
        self.armed = True

    def disarm(self) -> None:
        self.armed = False

    def _run(self) -> None:
        tick, monotonic, sleep = self.tick, time.monotonic, time.sleep
        due = monotonic() + tick
        while not self._stop.is_set():
            sleep(max(0.0, due - monotonic()))
            now = monotonic()
            late = now - due
            if self.armed and due - tick >= self._armed_at:
                if late > self.max_gap:
                    self.max_gap = late
                if late > COUNTED_GAP:
                    self.gaps += 1
            due = now + tick

    def values(self) -> dict:
        return {GAP_KEY: round(self.max_gap * 1e3, 3), COUNT_KEY: self.gaps}
