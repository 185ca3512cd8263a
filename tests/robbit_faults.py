"""Fault classes of the whole graph (issue 13), shared by tests/test_faults_graph.py and
`make faults` (bench/faults.py, which prints the table).

Each class runs the real stack (`robbit-stack`, every node its own process, real DDS) in a ROS
domain of its own, injects the fault and returns a :class:`FaultResult` per try: whether the
stack reported it, whether the torque went to zero where it must, whether the bag is readable
up to the fault (read back with the independent reader `rosbags`; a bag whose recorder was
killed is salvaged first), and how many messages are missing from it, counted against what
every node that exited cleanly logged as published (plus what the recorder itself reported
lost). Messages lost *silently* (missing and not reported) make a try fail.

Domains: a node killed with SIGKILL stays in the DDS graph until its lease expires (~20 s), and
the stack refuses a domain with Robbit nodes in it, so every stack run claims a fresh domain
(robbit_common.testing.claim_domain_id).
"""

from __future__ import annotations

from dataclasses import dataclass, field
import json
import math
import os
import pathlib
import re
import signal
import subprocess
import sys
import time

from robbit_common.testing import claim_domain_id, resolve_executable

NODES = ('sim_node', 'motor_driver', 'brake_trigger', 'mocap_node', 'gait_metrics', 'recorder')
RECORDED = (
    '/clock',
    '/robbit/sim/state',
    '/robbit/hw/motor/feedback',
    '/robbit/hw/motor/command',
    '/robbit/hw/servo/command',
    '/robbit/encoder',
    '/robbit/motor/torque_setpoint',
    '/robbit/motor/state',
    '/robbit/brake/command',
    '/robbit/brake/events',
    '/robbit/mocap/pose',
    '/robbit/gait/metrics',
)
FLUSH_PERIOD = 1.0  # [s] the recorder's flush period: what a killed recorder may lose
STALL_RUN = 30.0  # [s] of sim time of a stall try
STEAL_RUN = 30.0  # [s] of sim time of a steal try
STEAL_HOG = pathlib.Path(__file__).with_name('steal_hog.py')
LOCK_GAIN = 3e-3 * 1.5e-3 / 4.5e-3  # I_S*I_R/(I_S+I_R) of robbit.yaml [kg*m^2]


@dataclass
class FaultResult:
    fault: str  # fault class
    what: str  # this try
    reported: bool = False
    torque_zero: bool = True
    bag_readable: bool = False
    lost: int = 0  # messages missing from the bag (publishers' counts - bag)
    lost_reported: int = 0  # of them, reported by the recorder / the summary
    allowed_loss: int = 0  # unflushed messages a killed recorder may take with it
    trips: int = 0  # watchdog and stale-encoder trips, where the class allows none (steal)
    notes: list[str] = field(default_factory=list)
    figures: dict = field(default_factory=dict)  # what a class measured (steal: RTF, impulses)

    @property
    def silent_loss(self) -> int:
        return max(0, self.lost - self.lost_reported - self.allowed_loss)

    @property
    def survived(self) -> bool:
        return (
            self.reported
            and self.torque_zero
            and self.bag_readable
            and not self.silent_loss
            and not self.trips
        )


class StackRun:
    """`robbit-stack` as a process in its own domain; its stdout in a file, read as it grows."""

    def __init__(self, where: pathlib.Path, name: str, duration: float, *args, domain=None):
        self.where = where
        self.name = name
        self.domain = domain if domain is not None else _fresh_domain()
        self.env = {**os.environ, 'ROS_DOMAIN_ID': str(self.domain), 'PYTHONUNBUFFERED': '1'}
        self.bag = where / 'runs' / f'{name}.mcap'
        self.summary_path = where / f'{name}.summary.json'
        self.out_path = where / f'{name}.out'
        cmd = [
            str(resolve_executable('robbit_bringup', 'stack')),
            '--duration',
            str(duration),
            '--name',
            name,
            '--runs-dir',
            str(where / 'runs'),
            '--summary-json',
            str(self.summary_path),
            *args,
        ]
        self._out = open(self.out_path, 'w')  # noqa: SIM115 - closed in wait()
        self.proc = subprocess.Popen(
            cmd, stdout=self._out, stderr=subprocess.STDOUT, env=self.env, cwd=where
        )

    def output(self) -> str:
        if not self._out.closed:
            self._out.flush()
        return self.out_path.read_text(errors='replace')

    def wait_for(self, pattern: str, timeout: float = 90.0) -> re.Match:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            match = re.search(pattern, self.output())
            if match:
                return match
            if self.proc.poll() is not None:
                break
            time.sleep(0.1)
        raise AssertionError(f'{self.name}: no {pattern!r} in the stack output:\n{self.output()}')

    def connected(self) -> None:
        self.wait_for(r'graph connected')

    def pid(self, node: str) -> int:
        return int(self.wait_for(rf'started {node} \(pid (\d+)').group(1))

    def wait(self, timeout: float = 120.0) -> int:
        try:
            self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.proc.send_signal(signal.SIGINT)
            self.proc.wait(30)
        self._out.close()
        return self.proc.returncode

    def summary(self) -> dict | None:
        if not self.summary_path.exists():
            return None
        return json.loads(self.summary_path.read_text())

    def log(self, node: str) -> str:
        path = self.where / 'runs' / f'{self.name}.logs' / f'{node}.log'
        return path.read_text(errors='replace') if path.exists() else ''


DOMAINS = range(1, 101)
_claimed = []  # lock handles of the domains claimed here (held for the life of the process)


def _fresh_domain() -> int:
    """A free domain for one stack run, claimed without changing this process's own domain."""
    before = os.environ.get('ROS_DOMAIN_ID')
    _claimed.append(claim_domain_id(DOMAINS[0], DOMAINS[-1]))
    domain = int(os.environ['ROS_DOMAIN_ID'])
    if before is None:
        os.environ.pop('ROS_DOMAIN_ID', None)
    else:
        os.environ['ROS_DOMAIN_ID'] = before
    return domain


def read_bag(path: pathlib.Path) -> tuple[dict[str, int], dict[str, object]]:
    """(messages per topic, last message of the command topics), with rosbags."""
    from rosbags.highlevel import AnyReader

    counts: dict[str, int] = {}
    last = {}
    keep = ('/robbit/hw/motor/command', '/robbit/motor/torque_setpoint')
    with AnyReader([path]) as reader:
        for connection, _t, raw in reader.messages():
            counts[connection.topic] = counts.get(connection.topic, 0) + 1
            if connection.topic in keep:
                last[connection.topic] = reader.deserialize(raw, connection.msgtype)
    return counts, last


def published_by(summary: dict, exclude=()) -> dict[str, int]:
    """Recorded topics -> messages the cleanly exited nodes logged as published."""
    total: dict[str, int] = {}
    for node, counts in (summary or {}).get('published', {}).items():
        if node in exclude:
            continue
        for topic, n in counts.items():
            if topic in RECORDED:
                total[topic] = total.get(topic, 0) + n
    return total


def check_bag(result: FaultResult, run: StackRun, killed: str | None = None) -> dict:
    """Readable (salvaged first if the recorder was killed), and the loss against publishers."""
    bag = run.bag
    if killed == 'recorder':
        from robbit_bag.reader import salvage_file

        salvaged = bag.with_name(bag.stem + '.salvaged.mcap')
        try:
            report = salvage_file(bag, salvaged)
            result.notes.append(f'salvaged: {report.get("messages")} messages')
            bag = salvaged
        except Exception as error:
            result.notes.append(f'salvage failed: {error}')
            return {}
    try:
        counts, last = read_bag(bag)
        result.bag_readable = sum(counts.values()) > 0
    except Exception as error:
        result.notes.append(f'rosbags cannot read {bag.name}: {error}')
        return {}
    summary = run.summary()
    published = published_by(summary, exclude=(killed,) if killed else ())
    result.lost = sum(max(0, n - counts.get(topic, 0)) for topic, n in published.items())
    health = (summary or {}).get('health', {})
    # 'unrecorded' (published, not in the bag) already holds the recorder's sequence gaps
    result.lost_reported = max(health.get('recorder_lost') or 0, health.get('unrecorded') or 0)
    if killed == 'recorder':
        rate = sum(published.values()) / max((summary or {}).get('sim_time', 1.0), 1e-3)
        result.allowed_loss = math.ceil(rate * (FLUSH_PERIOD + 0.5))
    return last


def _torque_zero(result: FaultResult, run: StackRun, last: dict, killed: str) -> None:
    """The last current commanded is 0 mA, the last setpoint 0 N*m (the node that would have
    sent it is not the one killed); a killed motor_driver: the sim was stopped."""
    command = last.get('/robbit/hw/motor/command')
    setpoint = last.get('/robbit/motor/torque_setpoint')
    if killed == 'recorder':  # the bag ends before the shutdown: the drivers' logs say it
        result.torque_zero = 'zero current commanded on shutdown' in run.log('motor_driver')
    elif killed == 'motor_driver':
        result.torque_zero = 'final: sim time' in run.log('sim_node') and (
            setpoint is None or setpoint.torque == 0.0
        )
    else:
        result.torque_zero = command is not None and command.current_ma == 0
        if killed != 'brake_trigger':
            result.torque_zero &= setpoint is not None and setpoint.torque == 0.0
    if not result.torque_zero:
        result.notes.append(f'last command {command}, last setpoint {setpoint}')


def kill_each_node(where: pathlib.Path, nodes=NODES, after: float = 3.0) -> list[FaultResult]:
    """kill -9 of every node in turn, `after` s of wall time into a realtime run."""
    results = []
    for node in nodes:
        result = FaultResult('kill -9 of a node', node)
        run = StackRun(where, f'kill_{node}', 60.0)
        pid = run.pid(node)
        run.connected()
        time.sleep(after)
        os.kill(pid, signal.SIGKILL)
        code = run.wait()
        out = run.output()
        result.reported = code != 0 and f'{node} exited early with code -9' in out
        last = check_bag(result, run, killed=node)
        _torque_zero(result, run, last, node)
        results.append(result)
    return results


def second_graph(where: pathlib.Path) -> list[FaultResult]:
    """A second stack in the same domain (refused, the first run untouched), then a foreign
    /clock publisher (a sim_node in another namespace) joining mid-run (the run stops)."""
    first = StackRun(where, 'first', 60.0)
    first.connected()
    time.sleep(1.0)
    refused = FaultResult('second graph in the domain', 'second robbit-stack')
    second = StackRun(where, 'second', 5.0, domain=first.domain)
    code = second.wait()
    text = second.output()
    refused.reported = (
        code == 1
        and f'ROS_DOMAIN_ID {first.domain} already has a Robbit graph' in text
        and 'ROS_DOMAIN_ID=' in text
        and 'started' not in text
    )
    refused.bag_readable = not second.bag.exists()  # nothing of the second run was recorded
    if first.proc.poll() is not None:
        refused.reported = False
        refused.notes.append('the first run stopped')
    foreign = FaultResult('second graph in the domain', 'foreign /clock mid-run')
    sim = subprocess.Popen(
        [str(resolve_executable('robbit_sim', 'sim_node')), '--ros-args', '-r', '__ns:=/foreign'],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.STDOUT,
        env=first.env,
    )
    try:
        code = first.wait(60.0)
    finally:
        sim.send_signal(signal.SIGINT)
        sim.wait(20)
    out = first.output()
    foreign.reported = code == 1 and re.search(r'ERROR: 2 /clock publishers in ROS_DOMAIN_ID', out)
    foreign.reported = bool(foreign.reported)
    last = check_bag(foreign, first)
    _torque_zero(foreign, first, last, killed='')
    # the refused stack left the first run's bag whole too
    refused.bag_readable &= foreign.bag_readable
    refused.lost, refused.lost_reported = foreign.lost, foreign.lost_reported
    return [refused, foreign]


def cpu_hog(where: pathlib.Path, hogs: int = 2, seconds: float = 10.0) -> list[FaultResult]:
    """`hogs` busy processes beside the graph for `seconds`: the run degrades, it says so in
    its summary (RTF, trips), and every message missing from the bag is reported."""
    result = FaultResult('CPU hog beside the graph', f'{hogs} busy processes for {seconds:g} s')
    run = StackRun(where, 'hog', 15.0)
    run.connected()
    busy = [
        subprocess.Popen(
            [
                'python3',
                '-c',
                f'import time\nt = time.time() + {seconds}\nwhile time.time() < t: pass',
            ]
        )
        for _ in range(hogs)
    ]
    for proc in busy:
        proc.wait()
    code = run.wait()
    summary = run.summary() or {}
    out = run.output()
    result.reported = 'run summary' in out and 'health:' in out and code in (0, 1)
    result.notes.append(
        f'RTF {summary.get("realtime_factor", math.nan):.2f}, health {summary.get("health")}'
    )
    last = check_bag(result, run)
    _torque_zero(result, run, last, killed='')
    return [result]


def _gait_after(bag: pathlib.Path, after_s: float) -> dict:
    """What the robot did in sim/state after sim time `after_s`: brake locks, contact
    changes (hops), distance, the stance share (with rosbags)."""
    from rosbags.highlevel import AnyReader

    locks = hops = 0
    x0 = x1 = None
    contact = locked = None
    samples = in_contact = 0
    with AnyReader([bag]) as reader:
        states = [c for c in reader.connections if c.topic == '/robbit/sim/state']
        for connection, _t, raw in reader.messages(connections=states):
            msg = reader.deserialize(raw, connection.msgtype)
            if msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9 < after_s:
                continue
            x0 = msg.x if x0 is None else x0
            x1 = msg.x
            locks += int(bool(msg.brake_locked) and locked is False)
            hops += int(bool(msg.in_contact) and contact is False)
            contact, locked = bool(msg.in_contact), bool(msg.brake_locked)
            samples += 1
            in_contact += int(contact)
    return {
        'locks': locks,
        'hops': hops,
        'distance': (x1 - x0) if x0 is not None else 0.0,
        'stance_share': in_contact / samples if samples else 0.0,
    }


def stall(where: pathlib.Path, cases=None) -> list[FaultResult]:
    """Processes frozen mid-run with SIGSTOP, then SIGCONT. `cases`: (what, processes, s).

    By default the whole graph for 25 s (a VM or host freeze: sim time stops too, and the DDS
    participant leases, 20 s, expire: after the resume the samples stop for ~0.2 s while the
    participants find each other again, the flywheel overshoots the trigger speed, and the
    robot used to sit there braking every 0.1 s for ever), then brake_trigger alone for 5 s
    (the sim and the sample stream go on without it). The run must report what it lost
    (trips, losses), the torque must be zero at the end, and the robot must hop again: brake
    locks and forward distance in the last 12 s of sim time (the stall ends by 10 s)."""
    results = []
    for what, stopped, seconds in cases or (
        ('the whole graph', ('stack', *NODES), 25.0),
        ('brake_trigger alone', ('brake_trigger',), 5.0),
    ):
        result = FaultResult('stall (SIGSTOP, SIGCONT)', f'{what} for {seconds:g} s')
        name = 'stall_' + stopped[-1] if len(stopped) == 1 else 'stall_all'
        run = StackRun(where, name, STALL_RUN)
        pids = {node: run.pid(node) for node in NODES}
        pids['stack'] = run.proc.pid
        run.connected()
        time.sleep(4.0)
        for node in stopped:
            os.kill(pids[node], signal.SIGSTOP)
        time.sleep(seconds)
        for node in reversed(stopped):
            os.kill(pids[node], signal.SIGCONT)
        code = run.wait()
        out = run.output()
        result.reported = code in (0, 1) and 'run summary' in out and 'health:' in out
        last = check_bag(result, run)
        _torque_zero(result, run, last, killed='')
        if result.bag_readable:
            gait = _gait_after(run.bag, STALL_RUN - 12.0)
            result.notes.append(f'sim time {STALL_RUN - 12.0:g}-{STALL_RUN:g} s: {gait}')
            # hopping again: the brake locks at every hop, and the robot goes forward
            result.reported &= gait['locks'] >= 5 and gait['distance'] > 0.5
        missed = run.log('brake_trigger').count('did not lock')
        summary = run.summary() or {}
        result.notes.append(f'exit {code}, missed locks {missed}, health {summary.get("health")}')
        results.append(result)
    return results


def lock_impulses(bag: pathlib.Path, gain: float = LOCK_GAIN) -> list[float]:
    """The impulse at each brake lock, sim truth: gain * |flywheel speed| on the last sim/state
    before each brake_locked rising edge [N*m*s] (rosbags)."""
    from rosbags.highlevel import AnyReader

    locks, previous = [], None
    with AnyReader([bag]) as reader:
        states = [c for c in reader.connections if c.topic == '/robbit/sim/state']
        for connection, _t, raw in reader.messages(connections=states):
            msg = reader.deserialize(raw, connection.msgtype)
            if previous is not None and msg.brake_locked and not previous.brake_locked:
                locks.append(gain * abs(previous.flywheel_velocity))
            previous = msg
    return locks


def impulse_limit(bag: pathlib.Path) -> float | None:
    """brake_trigger's impulse_limit from the bag's robbit metadata (the run's parameters); a
    bag directory (a split recording) has it in every file: the first is read."""
    from mcap.reader import make_reader

    from robbit_bag.layout import bag_files

    with open(bag_files(bag)[0], 'rb') as handle:
        for record in make_reader(handle).iter_metadata():
            if record.name == 'robbit':
                params = json.loads(record.metadata.get('parameters', '{}'))
                section = params.get('/robbit/brake_trigger', {}).get('ros__parameters', {})
                return section.get('impulse_limit')
    return None


def steal_hog(percent: float, seconds: float, tree: int, cpu: int | None = None, seed=None):
    """tests/steal_hog.py as a process: a CPU's descheduling for ``seconds``, the threads of
    process ``tree`` (the stack and its nodes) that ran on it held there."""
    cmd = [sys.executable, str(STEAL_HOG), '--percent', str(percent), '--seconds', str(seconds)]
    cmd += ['--tree', str(tree)]
    if cpu is not None:
        cmd += ['--cpu', str(cpu)]
    if seed is not None:
        cmd += ['--seed', str(seed)]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def can_steal() -> str:
    """'' when this host lets a process take SCHED_FIFO (the hog needs it), else why not."""
    probe = subprocess.run(
        [sys.executable, str(STEAL_HOG), '--percent', '1', '--seconds', '0'],
        capture_output=True,
        text=True,
    )
    return '' if probe.returncode == 0 else (probe.stdout.strip() or probe.stderr.strip())


def steal(
    where: pathlib.Path, percent: float = 10.0, runs: int = 1, duration: float = STEAL_RUN
) -> list[FaultResult]:
    """A CPU's descheduling through realtime runs: the hypervisor's steal, reproduced by a
    SCHED_FIFO hog pinned to one CPU (a random one each time) for 20-80 ms at random times,
    ``percent`` % of one CPU in all (tests/steal_hog.py), the graph's threads that ran on the
    stalled CPU held there as on a descheduled vCPU. What stalls together survives: the
    control path runs on one CPU, so a stall of it freezes the whole chain, and the sim makes
    the time good at a bounded rate. Survived: the run finished normally with no watchdog
    or stale-encoder trip, the torque zero at the end, the bag whole. The figures of the
    issue-22 target (RTF, impulse at the lock against the limit, host steal) are in
    ``figures`` and the notes."""
    results = []
    for index in range(runs):
        what = f'{percent:g} % of one CPU in 20-80 ms stalls, {duration:g} s run {index + 1}'
        result = FaultResult('steal (a CPU descheduled)', what)
        run = StackRun(where, f'steal_{index}', duration)
        run.connected()
        hog = steal_hog(percent, duration, run.proc.pid, seed=index)
        code = run.wait()
        try:
            hog_out, _ = hog.communicate(timeout=duration + 30)
        except subprocess.TimeoutExpired:
            hog.kill()
            hog_out, _ = hog.communicate()
        out = run.output()
        summary = run.summary() or {}
        health = summary.get('health', {})
        result.trips = sum(
            health.get(k) or 0
            for k in ('watchdog_trips', 'stale_encoder_trips', 'wall_watchdog_trips')
        )
        try:
            stalls = json.loads(hog_out.strip().splitlines()[-1])
        except (ValueError, IndexError):
            stalls = {'error': hog_out.strip()[-300:]}
        result.reported = code == 0 and 'health:' in out and stalls.get('stalls', 0) > 0
        last = check_bag(result, run)
        _torque_zero(result, run, last, killed='')
        figures = {
            'rtf': summary.get('realtime_factor'),
            'trips': result.trips,
            'host_steal': health.get('host_steal'),
            'sched_gap_max_ms': health.get('sched_gap_max_ms'),
            'slips': health.get('slips'),
            'slipped_ms': health.get('slipped_ms'),
            'hog': stalls,
        }
        if result.bag_readable:
            limit = impulse_limit(run.bag)
            locks = lock_impulses(run.bag)[2:]  # after the first two hops, as test_stack
            if limit and locks:
                errors = [100.0 * (impulse / limit - 1.0) for impulse in locks]
                figures.update(lock_min=min(errors), lock_max=max(errors), locks=len(locks))
        result.figures = figures
        low, high = figures.get('lock_min', math.nan), figures.get('lock_max', math.nan)
        result.notes.append(
            f'exit {code}, RTF {figures["rtf"] or math.nan:.3f}, trips {result.trips}, host '
            f'steal {figures["host_steal"] or math.nan:.1f} %, lock impulse {low:+.2f} .. '
            f'{high:+.2f} % of the limit, slips {figures["slips"]}, gaps '
            f'{figures["sched_gap_max_ms"]}, hog {stalls}'
        )
        results.append(result)
    return results


def bad_values(where: pathlib.Path) -> list[FaultResult]:
    """NaN / inf / out-of-range values published on every topic of the graph mid-run (but
    /clock: a second clock is the second-graph class). The graph must live through each, the
    recorder write it, the stack finish normally."""
    from geometry_msgs.msg import PoseStamped

    from robbit_common.qos import contract_qos
    from robbit_msgs.msg import (
        BrakeCommand,
        BrakeEvent,
        EncoderState,
        GaitMetrics,
        HwMotorCommand,
        HwMotorFeedback,
        HwServoCommand,
        MotorCommand,
        MotorState,
        RobotState,
    )

    nan, inf = math.nan, math.inf
    # every writer with its topic's contract QoS, so that it matches every reader of the graph
    # (a best-effort sim/state writer matched none of the reliable readers)
    cases = [('motor/torque_setpoint', MotorCommand, {'torque': v}) for v in (nan, inf, -1e9)]
    cases += [
        ('hw/motor/command', HwMotorCommand, {'current_ma': v}) for v in (2**31 - 1, -(2**31))
    ]
    cases += [('hw/servo/command', HwServoCommand, {'pulse_us': v}) for v in (0, 65535)]
    cases += [('encoder', EncoderState, {'velocity': v, 'position': v}) for v in (nan, inf, -inf)]
    cases += [
        (
            'hw/motor/feedback',
            HwMotorFeedback,
            {'velocity_rpm': 2**31 - 1, 'position_counts': -(2**63), 'statusword': 0xFFFF},
        ),
        ('sim/state', RobotState, {'x': nan, 'y': inf, 'phi': nan}),
        ('motor/state', MotorState, {'current': nan, 'torque_applied': inf}),
        ('brake/command', BrakeCommand, {'engage': True}),
        ('brake/events', BrakeEvent, {'impulse': nan, 'relative_speed': inf}),
        ('gait/metrics', GaitMetrics, {'speed': nan, 'impulse_per_distance': inf}),
        # stamps the MCAP writer cannot take as they are (issue 13 item 2: the recorder died)
        ('motor/state', MotorState, {'header.stamp.sec': 2**31 - 1}),
        ('gait/metrics', GaitMetrics, {'header.stamp.sec': -(2**31)}),
        (
            'mocap/pose',
            PoseStamped,
            {'pose.position.x': nan, 'pose.orientation.w': inf},
        ),
    ]
    run = StackRun(where, 'bad_values', 14.0)
    run.connected()
    time.sleep(1.0)  # after the stack's domain check: our node may join now
    probe = _node_in_domain(run.domain, 'fault_injector')
    results = []
    try:
        publishers = {}
        for topic, msg_type, _ in cases:
            if topic not in publishers:
                publishers[topic] = probe.node.create_publisher(
                    msg_type, topic, contract_qos(topic, 10)
                )
        # matched by every reader of the graph (discovery is slow on a busy host: waiting for
        # one reader only, the recorder, let the first values miss motor_driver)
        from robbit_bringup import graph

        _, readers = graph.expected_endpoints(graph.sim_graph(record=True))
        for topic, publisher in publishers.items():
            probe.wait_for_subscribers(publisher, readers[graph.qualify(topic)], timeout=30.0)
        injecting = time.monotonic()
        for topic, msg_type, values in cases:
            msg = msg_type()
            for name, value in values.items():
                *path, leaf = name.split('.')
                target = msg
                for part in path:
                    target = getattr(target, part)
                setattr(target, leaf, value)
            for _ in range(5):  # a burst: best-effort readers get at least one
                publishers[topic].publish(msg)
                probe.spin_for(0.02)
            probe.spin_for(0.2)
            result = FaultResult('bad values on a topic', f'{topic} {values}')
            result.reported = run.proc.poll() is None  # the graph lives on
            if not result.reported:
                result.notes.append(
                    f'the stack had exited ({run.proc.returncode}) '
                    f'{time.monotonic() - injecting:.1f} s after the injection began'
                )
            results.append(result)
    finally:
        probe.close()
    code = run.wait()
    out = run.output()
    md = run.log('motor_driver')
    for result in results:
        result.reported &= code == 0
        if result.what.startswith('motor/torque_setpoint'):
            result.reported &= 'rejected non-finite torque setpoint' in md or 'clamped' in md
    last = check_bag(results[0], run)
    _torque_zero(results[0], run, last, killed='')
    for result in results[1:]:
        result.bag_readable = results[0].bag_readable
        result.torque_zero = results[0].torque_zero
    results[0].notes.append(out[-300:] if code else '')
    return results


def _node_in_domain(domain: int, name: str):
    """A TestNode in the stack's domain (rcl reads ROS_DOMAIN_ID when the context starts)."""
    from robbit_common.testing import TestNode

    before = os.environ.get('ROS_DOMAIN_ID')
    os.environ['ROS_DOMAIN_ID'] = str(domain)
    try:
        return TestNode(name)
    finally:
        if before is None:
            os.environ.pop('ROS_DOMAIN_ID', None)
        else:
            os.environ['ROS_DOMAIN_ID'] = before


def pytest_class(name: str, paths: list[str]) -> FaultResult:
    """A class the test suite already covers with many small tries: run those tests."""
    result = FaultResult(name, ' '.join(paths))
    proc = subprocess.run(
        ['python', '-m', 'pytest', '-q', '-p', 'no:cacheprovider', *paths],
        capture_output=True,
        text=True,
        cwd=pathlib.Path(__file__).resolve().parents[1],
        env={k: v for k, v in os.environ.items() if k != 'ROS_DOMAIN_ID'},
    )
    tail = proc.stdout.strip().splitlines()[-1] if proc.stdout.strip() else proc.stderr[-200:]
    passed = re.search(r'(\d+) passed', tail)
    failed = re.search(r'(\d+) failed', tail)
    result.tried = int(passed.group(1) if passed else 0) + int(failed.group(1) if failed else 0)
    result.passed = int(passed.group(1)) if passed else 0
    if proc.returncode != 0 and result.tried == result.passed:
        # nothing ran (a path that moved, a collection error): a try that did not survive,
        # never an empty row that reads as all survived
        result.tried += 1
    result.notes.append(tail)
    return result


def table(rows: list[tuple[str, int, int, str]]) -> str:
    """The fault table: class, tried, survived, messages lost."""
    head = ('fault class', 'tried', 'survived', 'messages lost')
    widths = [max(len(str(r[i])) for r in [head, *rows]) for i in range(4)]
    line = lambda r: '  '.join(str(v).ljust(w) for v, w in zip(r, widths))  # noqa: E731
    return '\n'.join([line(head), line(['-' * w for w in widths]), *(line(r) for r in rows)])


def summarize(results: list[FaultResult]) -> list[tuple[str, int, int, str]]:
    rows = {}
    for result in results:
        tried, survived, lost, reported, allowed = rows.get(result.fault, (0, 0, 0, 0, 0))
        rows[result.fault] = (
            tried + 1,
            survived + int(result.survived),
            lost + result.lost,
            reported + result.lost_reported,
            allowed + result.allowed_loss,
        )
    out = []
    for fault, (tried, survived, lost, reported, allowed) in rows.items():
        text = f'{lost}'
        if lost:
            text += (
                f' (reported {reported}' + (f', unflushed <= {allowed}' if allowed else '') + ')'
            )
        out.append((fault, tried, survived, text))
    return out
