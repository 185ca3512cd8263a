"""Control-loop benchmark: sim_node + motor_driver + brake_trigger as processes, realtime pacing.

Prints, for default parameters:
- brake latency: wall time from the hw/motor/feedback sample that crossed dζ_lim leaving the
  sim to the hw/servo/command it caused (p50/p99/max over the brakes of the run);
- the same path for every sample (feedback -> motor_driver -> encoder -> brake_trigger ->
  motor/torque_setpoint: the same three DDS hops and the same callbacks as the servo command,
  which brake_trigger publishes just before the setpoint), p50/p99 over ~1000 samples/s;
- its parts: sim -> encoder out of motor_driver, encoder -> setpoint out of brake_trigger,
  setpoint -> hw/motor/command back at the sim (the fourth hop, the torque path);
- the impulse overshoot at the lock: gain·ω_rel just before the lock (sim ground truth,
  sim/state) / dζ_lim − 1, and the trigger's own estimate / dζ_lim − 1;
- CPU use of each process.

Times are taken in this process (an observer subscribed to every topic of the loop), with the
sample's stamp as the key: every output of the chain carries the stamp of the feedback sample
that caused it. The observer's arrival time stands in for the sim's send and receive times;
both ends see one DDS hop of their own, so the difference is the loop's latency.

Usage: python bench/bench_control_loop.py [--duration 20] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import sys
import tempfile
import time

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / 'tests'))

NS_ARGS = ['--ros-args', '-r', '__ns:=/robbit']
GAIN = 3e-3 * 1.5e-3 / (3e-3 + 1.5e-3)  # I_S·I_R/(I_S+I_R), default inertias
IMPULSE_LIMIT = 0.058  # brake_trigger default


def claim_domain() -> object:
    from robbit_common.testing import claim_domain_id

    return claim_domain_id(101, 199)


def key(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def percentile(values, q):
    import numpy as np

    return float(np.percentile(values, q)) if len(values) else float('nan')


def cpu_seconds(pid: int) -> float:
    fields = pathlib.Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


class Observer:
    def __init__(self):
        import rclpy
        from rclpy.qos import (
            QoSProfile,
            ReliabilityPolicy,
            qos_profile_sensor_data,
        )

        from robbit_common.qos import contract_qos
        from robbit_msgs.msg import (
            BrakeEvent,
            EncoderState,
            HwMotorCommand,
            HwMotorFeedback,
            HwServoCommand,
            MotorCommand,
            RobotState,
        )

        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node('bench_observer', namespace='/robbit', context=self.context)
        self.executor = rclpy.executors.SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        now = time.perf_counter
        self.feedback, self.encoder, self.setpoint, self.command = {}, {}, {}, {}
        self.servo, self.events, self.states = [], [], []
        reliable = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
        sensor = qos_profile_sensor_data

        def store(table):
            return lambda m: table.setdefault(key(m.header.stamp), now())

        self.node.create_subscription(
            HwMotorFeedback, 'hw/motor/feedback', store(self.feedback), sensor
        )
        self.node.create_subscription(EncoderState, 'encoder', store(self.encoder), sensor)
        self.node.create_subscription(
            MotorCommand, 'motor/torque_setpoint', store(self.setpoint), reliable
        )
        self.node.create_subscription(
            HwMotorCommand, 'hw/motor/command', store(self.command), reliable
        )
        self.node.create_subscription(
            HwServoCommand,
            'hw/servo/command',
            lambda m: self.servo.append((key(m.header.stamp), m.pulse_us, now())),
            reliable,
        )
        self.node.create_subscription(
            BrakeEvent,
            'brake/events',
            self.events.append,
            contract_qos('brake/events', 100),
        )
        self.node.create_subscription(
            RobotState,
            'sim/state',
            lambda m: self.states.append(
                (key(m.header.stamp), m.flywheel_velocity, m.brake_locked)
            ),
            QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE),
        )

    def spin_for(self, seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.05)

    def close(self):
        import rclpy

        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def overshoot(states, events):
    """Per brake: (gain·ω_rel just before the lock)/dζ_lim − 1, from sim ground truth."""
    actual = []
    locked_before = True
    brake_times = sorted(key(e.header.stamp) for e in events)
    previous = None
    for stamp, omega, locked in states:
        rising = locked and not locked_before and previous is not None
        if rising and any(b <= stamp for b in brake_times):
            actual.append(GAIN * previous / IMPULSE_LIMIT - 1.0)
        locked_before = locked
        previous = omega
    return actual


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--duration', type=float, default=20.0, help='wall seconds measured')
    parser.add_argument('--warmup', type=float, default=3.0, help='wall seconds not measured')
    parser.add_argument('--json', help='write the figures to this file')
    args = parser.parse_args()
    lock = claim_domain()  # noqa: F841 - held for the run
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    from robbit_common.testing import RosProcess

    logs = pathlib.Path(tempfile.mkdtemp(prefix='bench_control_loop_'))
    sim_time = {'use_sim_time': True}
    observer = Observer()
    procs = {}
    try:
        procs['motor_driver'] = RosProcess(
            'robbit_control', 'motor_driver', NS_ARGS, sim_time, log_dir=logs
        )
        procs['brake_trigger'] = RosProcess(
            'robbit_control', 'brake_trigger', NS_ARGS, sim_time, log_dir=logs
        )
        observer.spin_for(2.0)  # let the controllers come up before the robot starts
        procs['sim_node'] = RosProcess(
            'robbit_sim', 'sim_node', NS_ARGS, {'pacing': 'realtime'}, log_dir=logs
        )
        deadline = time.monotonic() + 30
        while not observer.feedback:
            observer.spin_for(0.1)
            if time.monotonic() > deadline:
                raise RuntimeError(f'no feedback from sim_node; logs in {logs}')
        observer.spin_for(args.warmup)
        for table in (observer.feedback, observer.encoder, observer.setpoint, observer.command):
            table.clear()
        observer.servo.clear()
        observer.states.clear()
        n_events = len(observer.events)
        cpu0 = {name: cpu_seconds(p.proc.pid) for name, p in procs.items()}
        wall0 = time.monotonic()
        observer.spin_for(args.duration)
        wall = time.monotonic() - wall0
        cpu = {name: (cpu_seconds(p.proc.pid) - cpu0[name]) / wall for name, p in procs.items()}
    finally:
        for p in procs.values():
            p.stop()
        observer.close()

    fb, enc, sp, cmd = observer.feedback, observer.encoder, observer.setpoint, observer.command
    ms = 1e3

    def delays(src, dst):
        return [(dst[k] - src[k]) * ms for k in dst if k in src]

    engage = [(k, t) for k, pulse, t in observer.servo if pulse == 1600]
    brake = [(t - fb[k]) * ms for k, t in engage if k in fb]
    events = observer.events[n_events:]
    over_actual = overshoot(observer.states, events)
    over_estimate = [e.impulse / IMPULSE_LIMIT - 1.0 for e in events]
    figures = {
        'brakes': len(brake),
        'brake_latency_ms': {
            'p50': percentile(brake, 50),
            'p99': percentile(brake, 99),
            'max': max(brake, default=float('nan')),
        },
        'sample_latency_ms': {
            'p50': percentile(delays(fb, sp), 50),
            'p99': percentile(delays(fb, sp), 99),
            'samples': len(delays(fb, sp)),
        },
        'parts_p50_p99_ms': {
            'sim->encoder (motor_driver)': [percentile(delays(fb, enc), q) for q in (50, 99)],
            'encoder->setpoint (brake_trigger)': [
                percentile(delays(enc, sp), q) for q in (50, 99)
            ],
            'setpoint->hw command (motor_driver)': [
                percentile(delays(sp, cmd), q) for q in (50, 99)
            ],
            'sim->hw command (whole torque loop)': [
                percentile(delays(fb, cmd), q) for q in (50, 99)
            ],
        },
        'feedback_samples_seen': len(fb),
        'feedback_rate_hz': len(fb) / wall,
        'overshoot_at_lock': {
            'actual_mean': percentile(over_actual, 50) if over_actual else float('nan'),
            'actual_max': max(over_actual, default=float('nan')),
            'locks': len(over_actual),
            'estimate_mean': percentile(over_estimate, 50) if over_estimate else float('nan'),
            'estimate_max': max(over_estimate, default=float('nan')),
        },
        'cpu_cores': cpu,
        'logs': str(logs),
    }
    b, s = figures['brake_latency_ms'], figures['sample_latency_ms']
    o = figures['overshoot_at_lock']
    print(
        f'control loop, realtime pacing, {wall:.1f} s wall, {figures["feedback_rate_hz"]:.0f} '
        'feedback samples/s seen'
    )
    print(
        f'  brake latency (feedback out -> servo command in), {b and figures["brakes"]} '
        f'brakes: p50 {b["p50"]:.3f} ms  p99 {b["p99"]:.3f} ms  max {b["max"]:.3f} ms  '
        '(target p99 <= 2 ms)'
    )
    print(
        f'  same path every sample ({s["samples"]}): p50 {s["p50"]:.3f} ms  p99 {s["p99"]:.3f} ms'
    )
    for part, (p50, p99) in figures['parts_p50_p99_ms'].items():
        print(f'    {part:38s} p50 {p50:.3f} ms  p99 {p99:.3f} ms')
    print(
        f'  impulse overshoot at the lock (sim truth, {o["locks"]} locks): median '
        f'{o["actual_mean"] * 100:+.2f} %  max {o["actual_max"] * 100:+.2f} %  '
        '(target <= 2 %)'
    )
    print(
        f'    trigger estimate vs dzeta_lim: median {o["estimate_mean"] * 100:+.2f} %  '
        f'max {o["estimate_max"] * 100:+.2f} %'
    )
    print(
        '  CPU [cores]: '
        + ', '.join(f'{n} {c:.2f}' for n, c in cpu.items())
        + f'; load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores'
    )
    if args.json:
        pathlib.Path(args.json).write_text(json.dumps(figures, indent=2))
    return 0


if __name__ == '__main__':
    sys.exit(main())
