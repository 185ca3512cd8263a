"""When sim_node steps into its next control period in realtime pacing (ROS-free).

Sim time follows the wall clock times ``factor`` from an anchor (wall, sim). A host does not
always run the sim when it should: a busy CPU, a SIGSTOP, a vCPU the hypervisor took away (the
`steal` of /proc/stat, 1-11 % on the development VM). The sim then finds itself behind its
clock. Stepping at once through every period it owes would turn the stall into a burst of sim
time: 60 ms of samples in a millisecond, whose stamps run ahead of what the controllers can
answer, and their sim-time watchdogs trip (issue 22: 14 watchdog trips in a run whose sim_node
alone stalled for 60 ms every second). So the pacer

- catches up no faster than ``catchup`` times the clock: a stall of up to ``max_lag`` s is made
  good over the following periods, at most ``catchup - 1`` sim seconds gained per wall second
  (1.25: a 60 ms stall is caught up in 0.24 s). The controllers see samples come a little
  faster, never a burst; a stall that the whole control path shares (one vCPU descheduled,
  every control process on it: robbit_bringup.graph.CONTROL_CPU) leaves them nothing to catch;
- slips when it is more than ``max_lag`` behind: the time is given up (the anchor moves), counted
  in ``slips`` and ``slipped`` (sim seconds not caught up), and the run reports it.

``next_wake(sim_ns, now)`` -> the wall time at which to advance from the boundary ``sim_ns`` just
published to the next one. ``largest_lag``: how far behind its clock the sim ever was [s].
"""

from __future__ import annotations

NS_PER_S = 1_000_000_000


class RealtimePacer:
    """Wall-clock targets of the period boundaries, with bounded catch-up and counted slips."""

    def __init__(
        self,
        period_ns: int,
        factor: float = 1.0,
        catchup: float = 1.25,
        max_lag: float = 0.1,
    ) -> None:
        if period_ns <= 0:
            raise ValueError(f'period must be positive: {period_ns} ns')
        self.period_ns = int(period_ns)
        self.factor = factor
        self.catchup = catchup
        self.max_lag = max_lag
        self._check()
        self.slips = 0
        self.slipped = 0.0  # [s of sim time] given up by the slips
        self.largest_lag = 0.0  # [s of wall time] behind the clock, at its worst
        self._anchor: tuple[float, int] | None = None
        self._last_wake = 0.0  # the wake asked for at the last call
        self._last_call = 0.0  # the wall time of the last call (the loop woke after both)

    def _check(self) -> None:
        if not self.factor > 0.0:
            raise ValueError(f'realtime factor must be positive: {self.factor}')
        if not self.catchup >= 1.0:
            raise ValueError(f'catch-up rate must be at least 1 (the clock): {self.catchup}')
        if not self.max_lag >= 0.0:
            raise ValueError(f'max_lag must not be negative: {self.max_lag}')

    def configure(self, factor: float, catchup: float, max_lag: float) -> None:
        """New settings; a new factor re-anchors at the next boundary (no catch-up across it)."""
        if factor != self.factor:
            self._anchor = None
        self.factor, self.catchup, self.max_lag = factor, catchup, max_lag
        self._check()

    def reset(self) -> None:
        """Anchor afresh at the next boundary (start, a factor change)."""
        self._anchor = None

    def due(self, sim_ns: int) -> float:
        """The wall time the boundary ``sim_ns`` is due at (anchored)."""
        wall0, sim0 = self._anchor
        return wall0 + (sim_ns - sim0) / NS_PER_S / self.factor

    def next_wake(self, sim_ns: int, now: float) -> float:
        """When to step from boundary ``sim_ns`` (just published, at wall time ``now``)."""
        step = self.period_ns / NS_PER_S / self.factor  # one period of wall time
        # the loop woke for this period after both the wake it asked for and its last call
        woke, self._last_call = max(self._last_wake, self._last_call), now
        if self._anchor is None:
            self._anchor = (now, sim_ns)
            self._last_wake = now + step
            return self._last_wake
        lag = now - self.due(sim_ns)
        if lag > self.largest_lag:
            self.largest_lag = lag
        if lag > self.max_lag:
            # too far behind to catch up within the controllers' tolerance: give it up
            self.slips += 1
            self.slipped += lag * self.factor
            self._anchor = (now, sim_ns)
            self._last_wake = now + step
            return self._last_wake
        # on time: the period's boundary; behind: no sooner than the catch-up rate allows
        self._last_wake = max(self.due(sim_ns + self.period_ns), woke + step / self.catchup)
        return self._last_wake
