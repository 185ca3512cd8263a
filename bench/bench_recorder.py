"""Recorder benchmark: messages/s and MB/s sustained with nothing dropped, against the stack.

Runs the real recorder executable and a publisher process (this file with `publish`) that sends
the stack's topic mix at a speed factor of its rates: 1 kHz each of encoder, sim/state,
hw/motor/feedback, hw/motor/command, motor/torque_setpoint and /clock, 250 Hz mocap/pose,
100 Hz motor/state, 4 Hz brake/events (≈ 6.35 k msg/s at factor 1), with the stack's QoS:
encoder, hw/motor/feedback and mocap/pose best effort (their loss is reported), the rest
reliable with deep publisher histories so that "sent" means "delivered" (any shortfall there
is a recorder drop). For each factor it prints what was sent, what the bag holds, the rates, and
whether anything was dropped, and the recorder process's CPU (user + system over the stream,
in cores and per message). Usage: python bench/bench_recorder.py [SECONDS] [FACTORS...]
"""

import json
import os
import pathlib
import signal
import subprocess
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
SENSOR = {'encoder', 'hw/motor/feedback', 'mocap/pose'}  # sensor-data QoS, as in the stack
RATES = {  # topic: (type, messages per 1 ms step divisor)
    'encoder': ('robbit_msgs/msg/EncoderState', 1),
    'sim/state': ('robbit_msgs/msg/RobotState', 1),
    'hw/motor/feedback': ('robbit_msgs/msg/HwMotorFeedback', 1),
    'hw/motor/command': ('robbit_msgs/msg/HwMotorCommand', 1),
    'motor/torque_setpoint': ('robbit_msgs/msg/MotorCommand', 1),
    'mocap/pose': ('geometry_msgs/msg/PoseStamped', 4),
    'motor/state': ('robbit_msgs/msg/MotorState', 10),
    'brake/events': ('robbit_msgs/msg/BrakeEvent', 250),
}
STACK_RATE = 1000 * (1 + sum(1 / d for _, d in RATES.values()))  # msg/s incl. /clock


def publish(seconds: float, factor: float) -> None:
    import importlib

    import rclpy
    from rclpy.duration import Duration
    from rclpy.qos import (
        QoSProfile,
        QoSReliabilityPolicy,
        qos_profile_sensor_data,
    )
    from rosgraph_msgs.msg import Clock

    from robbit_common.qos import contract_qos

    rclpy.init()
    node = rclpy.create_node('bench_publisher', namespace='/robbit')
    reliable = QoSProfile(depth=5000, reliability=QoSReliabilityPolicy.RELIABLE)
    events = contract_qos('brake/events', 5000)
    pubs, msgs = {}, {}
    for topic, (type_name, _) in RATES.items():
        pkg, kind, name = type_name.split('/')
        cls = getattr(importlib.import_module(f'{pkg}.{kind}'), name)
        qos = (
            qos_profile_sensor_data
            if topic in SENSOR
            else events
            if topic == 'brake/events'
            else reliable
        )
        pubs[topic], msgs[topic] = node.create_publisher(cls, topic, qos), cls()
    clock_pub = node.create_publisher(Clock, '/clock', reliable)
    # /clock: the recorder's own subscription (the go waits for its matches anyway)
    while not (
        all(p.get_subscription_count() for p in pubs.values())
        and clock_pub.get_subscription_count() >= 1
    ):
        rclpy.spin_once(node, timeout_sec=0.05)
    print('READY', flush=True)
    sys.stdin.readline()  # go: the recorder's readers have matched every publisher
    sent = dict.fromkeys([*RATES, '/clock'], 0)
    steps = int(seconds * 1000)
    start = time.monotonic()
    for step in range(steps):
        target = start + step / (1000.0 * factor)
        delay = target - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        t_ns = 10**9 + step * 1_000_000
        clock = Clock()
        clock.clock.sec, clock.clock.nanosec = divmod(t_ns, 10**9)
        clock_pub.publish(clock)
        sent['/clock'] += 1
        for topic, (_, divisor) in RATES.items():
            if step % divisor == 0:
                msg = msgs[topic]
                msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t_ns, 10**9)
                pubs[topic].publish(msg)
                sent[topic] += 1
    end = time.monotonic()
    for topic, pub in [*pubs.items(), ('/clock', clock_pub)]:
        if topic not in SENSOR:
            pub.wait_for_all_acked(Duration(seconds=30))
    print('RESULT ' + json.dumps({'sent': sent, 'seconds': end - start}), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()


def run_level(seconds: float, factor: float, workdir: pathlib.Path, split: float = 0.0) -> dict:
    """One level; ``split`` > 0: the recorder splits every ``split`` s (a bag directory)."""
    from mcap.reader import make_reader

    sys.path.insert(0, str(ROOT / 'tests'))
    from robbit_bag.layout import bag_files
    from robbit_common.testing import resolve_executable

    suffix = f'{factor:g}' + (f'_split{split:g}' if split else '')
    bag = workdir / (f'bench_{suffix}' if split else f'bench_{suffix}.mcap')
    recorder_log = workdir / f'recorder_{suffix}.log'
    recorder = subprocess.Popen(
        [
            str(resolve_executable('robbit_bringup', 'recorder')),
            '--ros-args',
            '-r',
            '__ns:=/robbit',
            '-p',
            f'output:={bag}',
            '-p',
            'use_sim_time:=true',
            '-p',
            'overwrite:=true',
            *(['-p', f'max_bag_duration:={split}'] if split else []),
        ],
        stdout=open(recorder_log, 'w'),  # noqa: SIM115 - the child keeps it
        stderr=subprocess.STDOUT,
        start_new_session=True,
    )
    try:
        publisher = subprocess.Popen(
            [sys.executable, __file__, 'publish', str(seconds), str(factor)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
        )
        assert publisher.stdout.readline().strip() == 'READY'
        topics = ['/clock', *('/robbit/' + t for t in RATES)]
        while not all(
            f'matched 1 publisher(s) on {t}' in recorder_log.read_text() for t in topics
        ):
            time.sleep(0.05)  # the recorder logs the reader side of each match
        cpu_before, wall_before = process_cpu(recorder.pid), time.monotonic()
        publisher.stdin.write('go\n')
        publisher.stdin.flush()
        stdout, _ = publisher.communicate(timeout=seconds * 20 + 120)
        # the recorder's CPU while the stream ran (to the publisher's last ack)
        recorder_cpu = (process_cpu(recorder.pid) - cpu_before) / (time.monotonic() - wall_before)
        result = json.loads(next(ln for ln in stdout.splitlines() if ln.startswith('RESULT '))[7:])
    finally:  # never leave the recorder behind, whatever failed above
        recorder.send_signal(signal.SIGINT)
        try:
            recorder.wait(60)
        except subprocess.TimeoutExpired:
            recorder.kill()
    counts, payload = {}, 0
    files = bag_files(bag)
    for path in files:
        with open(path, 'rb') as f:
            for _, channel, message in make_reader(f).iter_messages(log_time_order=False):
                counts[channel.topic] = counts.get(channel.topic, 0) + 1
                payload += len(message.data)
    sent = {('/clock' if t == '/clock' else '/robbit/' + t): n for t, n in result['sent'].items()}
    sensor = {'/robbit/' + t for t in SENSOR}
    dropped = {
        t: n - counts.get(t, 0)
        for t, n in sent.items()
        if t not in sensor and counts.get(t, 0) != n
    }
    total = sum(counts.values())
    return {
        'factor': factor,
        'offered_rate': sum(sent.values()) / result['seconds'],
        'recorded': total,
        'sent': sum(sent.values()),
        'msg_per_s': total / result['seconds'],
        'mb_per_s': payload / result['seconds'] / 1e6,
        'file_mb': sum(p.stat().st_size for p in files) / 1e6,
        'files': len(files),
        'dropped_reliable': dropped,
        'sensor_loss': sum(sent[t] - counts.get(t, 0) for t in sensor),
        'recorder_cpu': recorder_cpu,
    }


def process_cpu(pid: int) -> float:
    """CPU time [s] a process has used so far (user + system, every thread)."""
    fields = pathlib.Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def claim_domain_id():
    """A ROS_DOMAIN_ID of its own (lock file, as the test runs do), kept while the bench runs."""
    from robbit_common import testing

    return testing.claim_domain_id(101, 160)


def main() -> None:
    if sys.argv[1:2] == ['publish']:
        publish(float(sys.argv[2]), float(sys.argv[3]))
        return
    lock = claim_domain_id()  # noqa: F841 - held until exit
    seconds = float(sys.argv[1]) if len(sys.argv) > 1 else 5.0
    factors = [float(f) for f in sys.argv[2:]] or [1.0, 2.0, 4.0, 8.0]
    split = min(1.0, seconds / 4)  # [s] per file of the split runs
    print(
        f'stack rate: {STACK_RATE:.0f} msg/s (factor 1); {seconds:g} s per level, each level '
        f'once into one file and once split every {split:g} s (max_bag_duration)'
    )
    levels = [(f, s) for f in factors for s in (0.0, split)]
    with tempfile.TemporaryDirectory() as tmp:
        for factor, every in levels:
            r = run_level(seconds, factor, pathlib.Path(tmp), every)
            verdict = (
                'nothing dropped'
                if not r['dropped_reliable']
                else (f'DROPPED {r["dropped_reliable"]}')
            )
            layout = f'{r["files"]} files' if every else 'one file'
            print(
                f'factor {factor:g} ({layout}): offered {r["offered_rate"]:.0f} msg/s, recorded '
                f'{r["recorded"]}/{r["sent"]} = {r["msg_per_s"]:.0f} msg/s, '
                f'{r["mb_per_s"]:.2f} MB/s payload, {r["file_mb"]:.2f} MB (zstd), '
                f'best-effort streams lost {r["sensor_loss"]}; reliable: {verdict}; '
                f'recorder CPU {r["recorder_cpu"]:.3f} cores '
                f'({1e6 * r["recorder_cpu"] / max(r["msg_per_s"], 1e-9):.1f} us/message)',
                flush=True,
            )


if __name__ == '__main__':
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    main()
