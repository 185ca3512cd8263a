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
# serial / topic bounds. Both stacks run the same controller on the same sim, but the serial
# run samples the encoder through the EPOS2 cycle, paced at the RS232 link's wire time: 73-88
# cycles/s in the stack (87-98 for the link alone), so the trigger sees a sample every ~12 ms
# and some brakes fire late with a larger impulse. Measured over 10 s (bench/bench_hil.py,
# docs/hardware.md "Topic vs serial links"): paced, topic 36 hops, 5.70-6.16 m, serial 34 hops,
# 5.43-6.17 m, lock overshoot max 16 %; earlier, unpaced in a saturated stack, topic 19-22 hops,
# serial 11-23 (one run of 13: -1.18 m, a 220 % overshoot hop after a 2 s stall of the link).
# Bounds: the worst measured ratios with a margin.
HOPS_RATIO = (0.45, 1.5)
# The demo control gives an irregular gait (docs/design.md, "Changes"): the distance of 10 s is
# chaotic. Healthy topic runs (every sample at the controller, RTF 1.00) travelled 0.68-1.41 m,
# serial ones 1.08-1.77 m, under the flywheel reading of the torque (the default then); the
# ratio bounds that spread, the hop ratio is the tight check.
DISTANCE_RATIO = (0.12, 3.0)
STARVED_GAP = 0.25  # [s] an encoder gap this long: the host starved the link, one rerun


def _ratios(topic, serial):
    return serial['hops'] / topic['hops'], serial['distance'] / topic['distance']


def _within(topic, serial):
    hops, distance = _ratios(topic, serial)
    return (
        HOPS_RATIO[0] <= hops <= HOPS_RATIO[1]
        and DISTANCE_RATIO[0] <= distance <= DISTANCE_RATIO[1]
    )


@pytest.fixture(scope='module')
def runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp('stack_emulated')
    results = {}
    for name, hardware in (('topic', 'sim'), ('serial', 'emulated')):
        out, summary, pids = run_stack(
            tmp, '--duration', DURATION, '--hardware', hardware, name=name
        )
        results[name] = (out, summary, pids, tmp / f'{name}.mcap', tmp / f'{name}.logs')
    topic, serial = results['topic'][1], results['serial'][1]
    if topic and serial and not _within(topic, serial):
        gap = analyse_bag(results['serial'][3], LIMIT)['encoder_gap_max']
        if gap > STARVED_GAP:  # not the control path: the host stalled the link; once more
            print(f'serial run outside the bounds after a {gap:.2f} s link stall: rerun')
            out, summary, pids = run_stack(
                tmp, '--duration', DURATION, '--hardware', 'emulated', name='serial2'
            )
            results['serial'] = (out, summary, pids, tmp / 'serial2.mcap', tmp / 'serial2.logs')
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
    hops, distance = _ratios(topic, serial)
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
