"""`stack --hardware emulated`: the whole graph over the serial links against the emulators.

motor_driver runs `transport: epos2` against the EPOS2 emulator, brake_trigger `servo_link:
serial` against the Arduino emulator; both emulators bridge to the sim's hw/* topics. The
robot must hop as it does over topics: one topic run and one serial run of 10 s sim time
each, compared on hops and distance (bounds in HOPS_RATIO / DISTANCE_RATIO, measured in
bench/bench_hil.py; see docs/hardware.md, "Topic vs serial links").
"""

import pathlib
import re
import sys

import pytest
from test_stack import assert_no_child_left, brake_events, run_stack

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / 'bench'))
from bench_hil import analyse_bag

pytestmark = pytest.mark.ros

LIMIT = 0.059  # robbit.yaml's brake_trigger impulse_limit [N*m*s]
DURATION = '10'
# serial / topic. Both stacks run the same controller on the same sim; the serial run samples
# the encoder through the EPOS2 cycle (a few hundred per second instead of 1000), so each
# trigger fires a little later and throws a slightly larger impulse: the gait stays, hop count
# and distance move by the run-to-run spread of the realtime stack (the host's load changes
# the control timing of both). Measured (bench_hil, 10 s, loaded 2-core host): see docs.
HOPS_RATIO = (0.6, 1.5)
DISTANCE_RATIO = (0.4, 2.0)


@pytest.fixture(scope='module')
def runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp('stack_emulated')
    results = {}
    for name, hardware in (('topic', 'sim'), ('serial', 'emulated')):
        out, summary, pids = run_stack(
            tmp, '--duration', DURATION, '--hardware', hardware, name=name
        )
        results[name] = (out, summary, pids, tmp / f'{name}.mcap', tmp / f'{name}.logs')
    return results


def test_serial_stack_runs_and_hops(runs):
    out, summary, pids, bag, logs = runs['serial']
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    assert 'exited early' not in out.stdout
    assert 'serial links up' in out.stdout
    started = set(re.findall(r'started (\w+) \(pid', out.stdout))
    assert {'epos2_emulator', 'servo_emulator', 'motor_driver', 'brake_trigger'} <= started
    assert_no_child_left(pids)
    assert summary['sim_time'] >= 10.0
    assert summary['hops'] >= 5, summary
    assert summary['distance'] > 0.2, summary
    events = brake_events(bag)
    assert len(events) >= summary['hops']  # the bag may hold one after the summary's end
    assert all(e.impulse >= LIMIT for e in events), [e.impulse for e in events]
    figures = analyse_bag(bag, LIMIT)
    assert figures['cycle_rate_median'] > 20.0, figures  # EPOS2 cycles/s inside the driver
    assert figures['lock_overshoot']['n'] >= 3, figures  # the servo link really locked it
    driver_log = (logs / 'motor_driver.log').read_text()
    assert 'operation enabled in current mode' in driver_log
    assert 'zero current and shutdown acknowledged' in driver_log  # drivers stop first
    assert 'READY' in (logs / 'brake_trigger.log').read_text()


def test_serial_stack_hops_like_the_topic_stack(runs):
    topic, serial = runs['topic'][1], runs['serial'][1]
    assert topic is not None and serial is not None
    hops = serial['hops'] / topic['hops']
    distance = serial['distance'] / topic['distance']
    report = (
        f'topic {topic["hops"]} hops {topic["distance"]:.3f} m, serial {serial["hops"]} hops '
        f'{serial["distance"]:.3f} m'
    )
    print(report)
    assert HOPS_RATIO[0] <= hops <= HOPS_RATIO[1], report
    assert DISTANCE_RATIO[0] <= distance <= DISTANCE_RATIO[1], report


def test_stack_refuses_lockstep_with_emulated_hardware(tmp_path):
    out, _, _ = run_stack(tmp_path, '--hardware', 'emulated', '--pacing', 'lockstep')
    assert out.returncode == 2
    assert 'lockstep does not apply to --hardware emulated' in out.stderr
    out, _, _ = run_stack(tmp_path, '--hardware', 'real')
    assert out.returncode == 2 and 'docs/hardware.md' in out.stderr
