"""Benchmark of sim_node in max pacing with every publisher on: real-time factor and its budget.

Prints figures, asserts nothing (target: real-time factor >= 10, issue 11).

1. The node as its own process (`sim_node`, pacing max), with a subscriber process on /clock,
   hw/motor/feedback and sim/state (so every publisher really sends) and a constant motor
   current (the robot rolls, the contact is active). The real-time factor is sim time over
   wall time, from the /clock stamps the subscriber receives.
2. The per-period budget, each part timed alone in this process (no profiler overhead):
   the compiled period (physics steps with the device models, one numba call), the state
   read-out, message filling + publishing, taking commands, an executor pass; the numpy
   reference period for comparison. The compute figure is the ceiling any node could reach
   with this core; the rest is ROS.
3. A cProfile of the node's loop in this process, grouped by part (profiler overhead inflates
   Python-heavy parts; the shares are what matters).

    python bench/bench_sim_node.py [--sim-time 10] [--profile-time 2]
"""

from __future__ import annotations

import argparse
import cProfile
import pathlib
import pstats
import subprocess
import sys
import time

SUBSCRIBER = r"""
import sys, time
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from rosgraph_msgs.msg import Clock
from robbit_common.polled import PolledGroup, never_dispatched, take_all
from robbit_msgs.msg import HwMotorCommand, HwMotorFeedback, RobotState
rclpy.init()
node = rclpy.create_node('bench_subscriber', namespace='/robbit')
group = PolledGroup()
# the graph's readers: /clock best effort (as rclpy's TimeSource), the sample stream best
# effort (SAMPLE_READER_QOS), sim/state reliable (the recorder); taken in batches every 2 ms
# like the recorder, so this process keeps up and every publisher really sends
best_effort = QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT)
reliable = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
subs = {
    'clock': node.create_subscription(Clock, '/clock', never_dispatched, best_effort,
                                      callback_group=group),
    'feedback': node.create_subscription(HwMotorFeedback, 'hw/motor/feedback',
                                         never_dispatched, best_effort, callback_group=group),
    'state': node.create_subscription(RobotState, 'sim/state', never_dispatched, reliable,
                                      callback_group=group),
}
counts = dict.fromkeys(subs, 0)
pub = node.create_publisher(HwMotorCommand, 'hw/motor/command', QoSProfile(depth=1))
sim_time = float(sys.argv[1])
first = last = None
while last is None or last[0] - first[0] < sim_time:
    time.sleep(0.002)
    now = time.monotonic()
    for key, sub in subs.items():
        for msg in take_all(sub):
            counts[key] += 1
            if key == 'clock':
                t = msg.clock.sec + msg.clock.nanosec * 1e-9
                if first is None:
                    first = (t, now)
                last = (t, now)
    if pub.get_subscription_count():
        pub.publish(HwMotorCommand(current_ma=1500))
wall = last[1] - first[1]
span = last[0] - first[0]
print(f'RESULT {span:.6f} {wall:.6f} {counts["clock"]} {counts["feedback"]} {counts["state"]}')
"""


def claim_domain() -> None:
    """A ROS_DOMAIN_ID of our own, with the same lock files as the test runs."""
    from robbit_common.testing import claim_domain_id

    globals()['_domain_lock'] = claim_domain_id(101, 199)


DEMO_RATES = (100.0, 250.0)  # /clock, sim/state [Hz] in robbit.yaml


def run_process(sim_time: float, rates: tuple[float, float]) -> dict:
    """sim_node in its own process with /clock and sim/state at `rates` [Hz]."""
    from ament_index_python.packages import get_package_prefix

    exe = pathlib.Path(get_package_prefix('robbit_sim'), 'lib', 'robbit_sim', 'sim_node')
    sub = subprocess.Popen(
        [sys.executable, '-c', SUBSCRIBER, str(sim_time)], stdout=subprocess.PIPE, text=True
    )
    sim = subprocess.Popen(
        [
            str(exe),
            '--ros-args',
            '-r',
            '__ns:=/robbit',
            '-p',
            'pacing:=max',
            '-p',
            'rtf_log_period:=0.0',
            '-p',
            f'clock_publish_rate:={rates[0]}',
            '-p',
            f'state_publish_rate:={rates[1]}',
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    out, _ = sub.communicate(timeout=600)
    sim.send_signal(2)
    log, _ = sim.communicate(timeout=30)
    line = next(x for x in out.splitlines() if x.startswith('RESULT'))
    span, wall, clocks, feedback, states = line.split()[1:]
    final = next((x for x in log.splitlines() if 'final:' in x), '')
    return {
        'span': float(span),
        'wall': float(wall),
        'clock': int(clocks),
        'feedback': int(feedback),
        'state': int(states),
        'node_log': final.split(']: ', 1)[-1],
    }


def per_call(fn, n: int) -> float:
    """Mean seconds per call of fn over n calls (after a short warm-up)."""
    for _ in range(min(200, n)):
        fn()
    start = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - start) / n


def budget(node, executor) -> list[tuple[str, float]]:
    """Microseconds per control period for each part, timed alone."""
    from robbit_sim.hardware import build_hardware

    hw = node.hw
    hw.command_current(1500)
    for _ in range(300):
        hw.advance()  # rolling, in contact
    reference = build_hardware(node._values, backend='numpy')
    reference.command_current(1500)
    for _ in range(300):
        reference.advance()
    parts = [
        (
            f'compute: SimulatedHardware.advance ({hw.steps_per_period} physics steps + EPOS2 '
            f'+ servo, one {hw.backend} call)',
            per_call(hw.advance, 20000),
        ),
        (
            'compute: state() + feedback() read-out',
            per_call(lambda: (hw.state(), hw.feedback()), 20000),
        ),
        (
            '  (the numpy reference period, backend numpy, for comparison)',
            per_call(reference.advance, 300),
        ),
    ]
    parts.append(
        (
            'publish: /clock + feedback + sim/state (fill + send)',
            per_call(node.publish_period, 2000),
        )
    )
    node._next_service_poll = float('inf')  # take commands only
    parts.append(
        (
            'take commands (2 subscriptions, no wait set)',
            per_call(lambda: node._poll(executor), 2000),
        )
    )
    parts.append(
        (
            'executor pass spin_once(0) (every 10 ms in max pacing)',
            per_call(lambda: executor.spin_once(timeout_sec=0.0), 500),
        )
    )
    node._next_service_poll = 0.0
    return [(name, seconds * 1e6) for name, seconds in parts]


GROUPS = (
    ('physics + devices (compiled period)', ('physics/', 'devices.py', 'hardware.py')),
    ('rclpy publish', ('publisher.py', "method 'publish'", 'pybind11.publish')),
    (
        'rclpy executor / take',
        (
            'executors.py',
            'pybind11.wait',
            'take_message',
            'waitable.py',
            'callback_groups.py',
            'contextlib',
            'event_handler.py',
            'subscription.py',
            'timer.py',
            'guard_condition.py',
        ),
    ),
    ('message classes', ('/msg/_',)),
    ('sim_node', ('sim_node.py',)),
)


def profile(node, executor, seconds: float) -> None:
    start_ns = node.hw.time_ns
    prof = cProfile.Profile()
    wall = time.perf_counter()
    prof.enable()
    node.run(executor, until_sim_time=start_ns / 1e9 + seconds)
    prof.disable()
    wall = time.perf_counter() - wall
    stats = pstats.Stats(prof)
    totals = {name: 0.0 for name, _ in GROUPS}
    totals['other'] = 0.0
    for (filename, _, func), (_, _, tottime, _, _) in stats.stats.items():
        key = f'{filename}:{func}'
        for name, patterns in GROUPS:
            if any(p in key for p in patterns):
                totals[name] += tottime
                break
        else:
            totals['other'] += tottime
    total = sum(totals.values())
    print(
        f'\n3. cProfile of the loop, {seconds:g} s sim time in {wall:.2f} s wall '
        f'(RTF {seconds / wall:.2f} under the profiler), own time by part:'
    )
    for name, value in sorted(totals.items(), key=lambda kv: -kv[1]):
        print(f'   {name:24s} {100 * value / total:5.1f} %')
    print('   top functions by own time:')
    stats.sort_stats('tottime')
    rows = sorted(stats.stats.items(), key=lambda kv: -kv[1][2])[:8]
    for (filename, line, func), (_, ncalls, tottime, _, _) in rows:
        where = f'{pathlib.Path(filename).name}:{line}({func})'
        print(f'   {1e6 * tottime / ncalls:8.1f} us/call x {ncalls:6d}  {where}')


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--sim-time', type=float, default=10.0)
    parser.add_argument('--profile-time', type=float, default=2.0)
    args = parser.parse_args()
    claim_domain()

    print(
        'sim_node benchmark (pacing max, hw/motor/feedback at 1 kHz, one subscriber process '
        'taking every stream in batches, motor at 1.5 A)'
    )
    # the demo config's rates (robbit_bringup/config/robbit.yaml), then every stream at 1 kHz
    for label, rates in (('demo rates', DEMO_RATES), ('all at 1 kHz', (1000.0, 1000.0))):
        result = run_process(args.sim_time, rates)
        rtf = result['span'] / result['wall']
        print(
            f'1. separate process, {label} (/clock {rates[0]:g} Hz, sim/state {rates[1]:g} Hz): '
            f'{result["span"]:.2f} s sim in {result["wall"]:.2f} s wall -> real-time factor '
            f'{rtf:.2f} (target >= 10: '
            + ('met' if rtf >= 10 else f'missed by a factor {10 / rtf:.2f}')
            + ')'
        )
        span = result['span']
        print(
            f'   received {result["clock"]} /clock (~{round(span * rates[0])} sent), '
            f'{result["feedback"]} feedback (~{round(span * 1000)}), {result["state"]} '
            f'sim/state (~{round(span * rates[1])})'
        )
        print(f'   node log: {result["node_log"]}')

    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from robbit_sim.sim_node import SimNode

    rclpy.init(
        args=[
            '--ros-args',
            '-r',
            '__ns:=/robbit_bench',
            '-p',
            'pacing:=max',
            '-p',
            'rtf_log_period:=0.0',
        ]
    )
    node = SimNode()
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    parts = budget(node, executor)
    per_period = sum(
        us for name, us in parts if not name.startswith('  ') and 'executor' not in name
    )
    per_period += next(us for name, us in parts if 'executor' in name) / 10.0
    print('\n2. budget per 1 ms control period, each part timed alone [us]:')
    for name, us in parts:
        print(f'   {us:8.1f}  {name}')
    print(
        f'   {per_period:8.1f}  sum (executor pass amortised over 10 periods) -> '
        f'RTF ceiling {1000.0 / per_period:.2f}'
    )
    compute = parts[0][1] + parts[1][1]
    print(
        f'   compute alone (period + read-out): {compute:.1f} us/period -> RTF ceiling '
        f'{1000.0 / compute:.0f}; RTF 10 needs <= 100 us per period for everything'
    )
    profile(node, executor, args.profile_time)
    node.destroy_node()
    rclpy.try_shutdown()


if __name__ == '__main__':
    main()
