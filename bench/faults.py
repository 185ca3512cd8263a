"""`make faults`: run every fault class of issues 13 and 22 against the real stack and print the
table (fault class, tried, survived, messages lost). The classes are tests/robbit_faults.py
(the fault suite tests/test_faults_graph.py asserts on the same runs); bad files and serial
faults are the suite's own many small tries (pytest counts). The steal class runs
STEAL_RUNS realtime runs of 30 s (the issue-22 target: 5 of 5 without a trip) and needs the
right to SCHED_FIFO; without it the row says so."""

from __future__ import annotations

import pathlib
import sys
import tempfile

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / 'tests'))

import robbit_faults as faults

STEAL_RUNS = 5

SMALL_TRIES = {
    'bad files to every reader': ['tests/test_faults_inputs.py'],
    'serial faults (EPOS2, servo links)': [
        'tests/test_emulator_epos2_link.py',
        'tests/test_hil_transports.py',
        'tests/test_emulator_arduino.py',
        'robbit_sim/test/test_emulator_epos2_core.py',
        'robbit_sim/test/test_emulator_arduino_core.py',
    ],
}


def main() -> int:
    faults.DOMAINS = range(101, 201)  # make bench's range: test runs claim 1..100
    where = pathlib.Path(tempfile.mkdtemp(prefix='robbit-faults-'))
    results = []
    steal_skipped = faults.can_steal()
    for run in (
        faults.kill_each_node,
        faults.second_graph,
        faults.cpu_hog,
        faults.stall,
        lambda where: [] if steal_skipped else faults.steal(where, runs=STEAL_RUNS),
        faults.bad_values,
    ):
        found = run(where)
        for result in found:
            state = 'ok' if result.survived else 'FAILED'
            print(f'{result.fault}: {result.what}: {state} {"; ".join(map(str, result.notes))}')
        results += found
    rows = faults.summarize(results)
    if steal_skipped:
        print(f'steal (a CPU descheduled): not tried: {steal_skipped}')
    for name, paths in SMALL_TRIES.items():
        result = faults.pytest_class(name, paths)
        rows.append((name, result.tried, result.passed, '-'))
    print(faults.table(rows))
    print(f'(bags and logs: {where})')
    return 0 if all(tried == survived for _, tried, survived, _ in rows) else 1


if __name__ == '__main__':
    sys.exit(main())
