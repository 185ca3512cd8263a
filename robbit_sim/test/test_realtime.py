"""robbit_sim.realtime.RealtimePacer: a stall of the sim is caught up at a bounded rate or given
up as a counted slip, never turned into a burst of sim time (ROS-free, simulated wall clock)."""

import pytest

from robbit_sim.realtime import NS_PER_S, RealtimePacer

PERIOD = 1_000_000  # 1 ms


def run(pacer, seconds, stalls=(), work=0.0001):
    """Step the pacer like sim_node's loop for ``seconds`` of wall time; ``stalls`` are
    (wall time, duration) the process is frozen. Returns [(wall time of the step, sim ns)]."""
    now, sim, steps = 0.0, 0, []
    pending = sorted(stalls)
    while now < seconds:
        wake = pacer.next_wake(sim, now)
        now = max(now, wake)
        while pending and pending[0][0] <= now:
            now += pending.pop(0)[1]
        sim += PERIOD
        steps.append((now, sim))
        now += work  # the period's physics and publishing
    return steps


def largest_advance(steps, window):
    """The most sim time [s] any `window` s of wall time carries."""
    best, first = 0.0, 0
    for last in range(len(steps)):
        while steps[last][0] - steps[first][0] > window:
            first += 1
        best = max(best, (steps[last][1] - steps[first][1]) / NS_PER_S)
    return best


@pytest.mark.parametrize('factor', [1.0, 2.0, 0.5])
def test_on_a_quiet_host_sim_time_follows_the_clock(factor):
    pacer = RealtimePacer(PERIOD, factor)
    steps = run(pacer, 2.0)
    wall, sim = steps[-1]
    assert sim / NS_PER_S == pytest.approx(wall * factor, abs=2e-3)
    assert pacer.slips == 0 and pacer.largest_lag < 2e-4


def test_a_stall_below_max_lag_is_caught_up_at_the_catchup_rate_not_in_a_burst():
    pacer = RealtimePacer(PERIOD, 1.0, catchup=1.25, max_lag=0.1)
    steps = run(pacer, 2.0, stalls=[(0.5, 0.060), (1.2, 0.080)])
    # never more than 1.25 x the wall time (plus a period) in any 10 ms window: the old pacer
    # stepped the 60 ms it owed within a millisecond
    assert largest_advance(steps, 0.010) <= 0.010 * 1.25 + 2e-3
    # ... and it is all made good: no slip, sim time back on the clock by the end
    assert pacer.slips == 0 and pacer.slipped == 0.0
    wall, sim = steps[-1]
    assert sim / NS_PER_S == pytest.approx(wall, abs=2e-3)
    assert pacer.largest_lag == pytest.approx(0.080, abs=2e-3)


def test_a_stall_beyond_max_lag_is_a_counted_slip():
    pacer = RealtimePacer(PERIOD, 1.0, catchup=1.25, max_lag=0.1)
    steps = run(pacer, 2.0, stalls=[(0.5, 0.300)])
    assert pacer.slips == 1
    assert pacer.slipped == pytest.approx(0.300, abs=2e-3)
    assert largest_advance(steps, 0.010) <= 0.010 * 1.25 + 2e-3
    wall, sim = steps[-1]
    assert wall - sim / NS_PER_S == pytest.approx(0.300, abs=3e-3)  # given up, not caught up


def test_catching_up_takes_the_time_the_rate_allows():
    pacer = RealtimePacer(PERIOD, 1.0, catchup=1.25, max_lag=0.1)
    steps = run(pacer, 1.0, stalls=[(0.2, 0.050)])
    # behind by 50 ms, gaining 0.25 s per s: back on the clock ~0.2 s after the stall
    behind = [(w, w - s / NS_PER_S) for w, s in steps if w > 0.25]
    caught = next(w for w, lag in behind if lag < 1.5e-3)
    assert 0.25 + 0.17 < caught < 0.25 + 0.23


def test_a_new_factor_anchors_afresh_and_bad_settings_are_refused():
    pacer = RealtimePacer(PERIOD, 1.0)
    run(pacer, 0.1)
    pacer.configure(2.0, 1.25, 0.1)
    assert pacer.next_wake(0, 5.0) == pytest.approx(5.0 + 0.0005)
    with pytest.raises(ValueError, match='catch-up'):
        RealtimePacer(PERIOD, 1.0, catchup=0.9)
    with pytest.raises(ValueError, match='factor'):
        RealtimePacer(PERIOD, 0.0)
