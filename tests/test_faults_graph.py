"""Fault suite, the whole graph (issue 13): real processes, real DDS, bags read by rosbags.

Each fault class runs once per module (tests/robbit_faults.py, shared with `make faults`) and
the tests assert on what it found: kill -9 of every node in turn (the stack reports it, the
torque goes to zero where it must, the bag is readable up to the fault and nothing is missing
that was not reported), a second graph in the domain (refused; a foreign /clock stops the run
with an ERROR), a CPU hog beside the graph (the run degrades but reports it, nothing lost
silently), a stall (SIGSTOP/SIGCONT of the whole graph for 25 s, of brake_trigger for 5 s:
the robot hops again afterwards), a CPU's descheduling (steal: a SCHED_FIFO hog on one CPU for
20-80 ms at random times, 10 % of one CPU, the graph's threads on it held there: no trip, issue
22), and bad values (NaN / inf / out of range) on every topic (the graph lives on).
Bad files and serial faults: tests/test_faults_inputs.py, robbit_sim/test (serial links).
"""

from __future__ import annotations

import pytest
import robbit_faults as faults


@pytest.fixture(scope='module')
def where(tmp_path_factory):
    return tmp_path_factory.mktemp('faults')


FOUND: list = []  # every try of the module, for the table of the last test


@pytest.fixture(scope='module')
def kills(where):
    results = faults.kill_each_node(where)
    FOUND.extend(results)
    return {r.what: r for r in results}


@pytest.mark.parametrize('node', faults.NODES)
def test_kill_9_of_each_node_is_reported_safe_and_recorded(kills, node):
    result = kills[node]
    assert result.reported, result.notes
    assert result.torque_zero, result.notes
    assert result.bag_readable, result.notes
    assert result.silent_loss == 0, (result.lost, result.lost_reported, result.notes)


def test_a_second_graph_is_refused_and_a_foreign_clock_stops_the_run(where):
    refused, foreign = faults.second_graph(where)
    FOUND.extend((refused, foreign))
    assert refused.survived, refused.notes
    assert foreign.survived, foreign.notes


def test_a_cpu_hog_degrades_the_run_but_loses_nothing_silently(where):
    (result,) = faults.cpu_hog(where)
    FOUND.append(result)
    assert result.survived, result.notes


def test_a_stalled_graph_or_node_recovers_and_the_robot_hops_again(where):
    results = faults.stall(where)
    FOUND.extend(results)
    failed = [(r.what, r.notes) for r in results if not r.survived]
    assert not failed


def test_a_descheduled_cpu_trips_nothing(where):
    why = faults.can_steal()
    if why:
        pytest.skip(f'the steal hog needs SCHED_FIFO: {why}')
    (result,) = faults.steal(where)
    FOUND.append(result)
    assert result.survived, (result.trips, result.notes)


def test_bad_values_on_every_topic_leave_the_graph_running(where):
    results = faults.bad_values(where)
    FOUND.extend(results)
    assert len(results) >= 16
    failed = [(r.what, r.notes) for r in results if not r.survived]
    assert not failed


def test_fault_table(where):
    """The table `make faults` prints, from this module's runs (written beside their bags)."""
    table = faults.table(faults.summarize(FOUND))
    (where / 'fault_table.txt').write_text(table + '\n')
    print(table)
    classes = 5 if faults.can_steal() else 6  # steal needs the right to SCHED_FIFO
    assert len({r.fault for r in FOUND}) == classes, table
