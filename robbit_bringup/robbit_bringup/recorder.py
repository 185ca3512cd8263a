"""Recorder node: the robbit topics, serialized, into one rosbag2-compatible MCAP file.

``ros2 run robbit_bringup recorder --ros-args -r __ns:=/robbit -p output:=runs/demo.mcap
-p use_sim_time:=true``

Subscribes raw (CDR bytes, no deserialisation) to every requested topic as soon as a publisher
for it appears (discovery keeps running until stop), with rosbag2's QoS rule: reliable /
transient-local only if every publisher offers it. The file layout is robbit_bag.writer's (rosbag2
conventions).

Messages are not dispatched by the executor one callback at a time: every ``poll_period`` s of
wall time the node takes everything queued in each subscription (``take_all``). An executor
dispatch costs 50-150 us of CPU per message, as much as the rest of the recorder together; a
take costs a few us. The subscriptions' history (``queue_depth``) holds what arrives between
two polls, and a latency of a few ms costs a recorder nothing.

Timestamps:

- ``log_time`` = receive time. With ``use_sim_time`` that is the later of the latest /clock
  value and the message's own header stamp (a sim-time stamp is never later than the moment
  its message arrives), so log times keep the stamps' resolution when /clock runs slower than
  the sensors, and each topic's log times follow its stamps. A stamp more than 1 s ahead of
  the clock is not trusted for this (a wall-clock stamp). Without sim time: rmw's receive
  timestamp (system time). On each topic it never goes back (a message that arrives with an
  older stamp than its predecessor, as after a clock that jumped back, keeps the predecessor's
  log time), so a time-ordered read gives every topic in arrival order.
- Before the first /clock message (sim time only) messages are held in memory and written with
  ``log_time`` = the first clock value when it arrives: nothing is dropped and the bag timeline
  never starts at 0 then jumps (rosbag2 instead drops them). They are not crash-safe until
  then. If no clock ever arrives they are written at stop with their header stamp (else 0).
- ``publish_time`` = the message's ``header.stamp`` (its leading Time, so /clock's own value)
  when its type starts with one, else the ``log_time``; a stamp that cannot be stored (negative)
  is replaced by the ``log_time`` and counted.
- ``sequence`` = the publisher's sequence number of the message (rmw's
  publication_sequence_number). A gap in it on a topic with one publisher is a message the
  recorder did not get; those are counted per topic, logged, and written to the bag (the
  ``robbit_recorder`` metadata record and the rosbag2 record's custom data).

The file is flushed every ``flush_period`` seconds of wall time (steady clock, also while sim
time is paused) and finished cleanly on SIGINT/SIGTERM; the last log line gives the per-topic
counts. A ``robbit`` Metadata record written at the start holds the run's parameters and the
project version (it survives a crash); a ``rosbag2`` record at the end makes ``ros2 bag info``
work on the bare file.
"""

from __future__ import annotations

import datetime
import importlib
import importlib.metadata
import json
import os
import pathlib
import re
import subprocess
import sys
import time

os.environ.setdefault('AMENT_PREFIX_PATH', sys.prefix)

from rcl_interfaces.msg import (
    SetParametersResult,
)
import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.qos import (
    QoSDurabilityPolicy,
    QoSHistoryPolicy,
    QoSProfile,
    QoSReliabilityPolicy,
)
from rclpy.signals import SignalHandlerOptions
from rclpy.time import Time
from std_srvs.srv import Trigger
import yaml

from robbit_bag.layout import split_directory
from robbit_bag.split_writer import SnapshotCache, SplitBagWriter
from robbit_bag.writer import (
    COMPRESSIONS,
    McapBagWriter,
    adapt_qos_to_offers,
    has_header_first,
    leading_stamp_ns,
    message_definition,
    qos_dict,
)
from robbit_common import params as robbit_params
from robbit_common import topics as contract
from robbit_common.param_spec import ParamSpec
from robbit_common.params import STARTUP_ERRORS, RobbitNode, startup_failed
from robbit_common.polled import PolledGroup, take_all
from robbit_common.polled import never_dispatched as _never_dispatched
from robbit_common.stop_flag import stop_on_signals

# docs/design.md §4: every robbit topic (relative, so the namespace moves them), mocap and /clock.
DEFAULT_TOPICS = list(contract.RECORDED_TOPICS)
ALL_TOPICS = '*'
TAKE_LIMIT = 20000  # messages taken from one subscription per poll at most
FUTURE_STAMP_NS = 1_000_000_000  # a stamp this far ahead of /clock does not advance the time
UINT64_MAX = (1 << 64) - 1
_NEVER_RECORDED = ('/rosout', '/parameter_events')
# The types and the QoS the stack's publishers offer (robbit_common.topics), subscribed at
# start-up (see Recorder.subscribe_expected); discovery corrects any that the real offers
# contradict.
EXPECTED_TOPICS = {t.name: (t.type, t.reliability, t.durability) for t in contract.TOPICS}


def _stricter(adapted: dict, record: dict) -> bool:
    """Whether the offers allow a more reliable or more durable subscription than record's."""
    return (adapted['reliability'] == 'reliable' and record['reliability'] != 'reliable') or (
        adapted['durability'] == 'transient_local' and record['durability'] != 'transient_local'
    )


def _compatible(record: dict, adapted: dict) -> bool:
    """Whether a subscription with record's QoS matches every offer (adapted: rosbag2 rule)."""
    if record['reliability'] == 'reliable' and adapted['reliability'] != 'reliable':
        return False
    return not (
        record['durability'] == 'transient_local' and adapted['durability'] != 'transient_local'
    )


def project_version() -> dict:
    """Package version plus the git commit of the source tree when it is a checkout."""
    try:
        version = importlib.metadata.version('robbit_bringup')
    except importlib.metadata.PackageNotFoundError:
        version = 'unknown'
    root = os.environ.get('ROBBIT_ROOT') or str(pathlib.Path(__file__).resolve().parents[2])
    commit = ''
    try:
        out = subprocess.run(
            ['git', '-C', root, 'describe', '--always', '--dirty', '--abbrev=12'],
            capture_output=True,
            text=True,
            timeout=2.0,
            check=False,
        )
        commit = out.stdout.strip() if out.returncode == 0 else ''
    except (OSError, subprocess.SubprocessError):
        pass
    return {'project_version': version, 'git_commit': commit}


def load_run_parameters(value: str):
    """run_parameters: '' -> {}, a file path -> its YAML/JSON, else the text as YAML/JSON."""
    if not value:
        return {}, ''
    path = pathlib.Path(value)
    source = 'inline'
    try:
        if len(value) < 4096 and path.is_file():
            value, source = path.read_text(), str(path.resolve())
    except OSError:
        pass
    return yaml.safe_load(value), source


def _duration(duration) -> dict:
    ns = duration.nanoseconds
    return {'sec': ns // 1_000_000_000, 'nsec': ns % 1_000_000_000}


def offered_qos(info) -> dict:
    """A publisher's TopicEndpointInfo QoS in rosbag2's v9 layout."""
    qos = info.qos_profile
    return qos_dict(
        reliability=qos.reliability.name.lower(),
        durability=qos.durability.name.lower(),
        history=qos.history.name.lower(),
        depth=qos.depth,
        deadline=_duration(qos.deadline),
        lifespan=_duration(qos.lifespan),
        liveliness=qos.liveliness.name.lower(),
        liveliness_lease_duration=_duration(qos.liveliness_lease_duration),
        avoid_ros_namespace_conventions=qos.avoid_ros_namespace_conventions,
    )


def message_class(type_name: str):
    package, kind, name = type_name.split('/')
    return getattr(importlib.import_module(f'{package}.{kind}'), name)


RECORDER_PARAMETERS = (
    ParamSpec('output', 'runs/run.mcap', '', 'path of the .mcap file to write', read_only=True),
    ParamSpec(
        'topics',
        DEFAULT_TOPICS,
        '',
        "topics to record (relative names resolve in the namespace); '*' records every topic",
        read_only=True,
    ),
    ParamSpec(
        'flush_period',
        0.5,
        '',
        'wall-clock period of file flushes [s]: the most a crash loses',
        0.05,
        60.0,
        True,
    ),
    ParamSpec('compression', 'zstd', '', 'chunk compression: zstd, lz4 or none', read_only=True),
    ParamSpec(
        'run_parameters',
        '',
        '',
        "the run's parameters for the robbit metadata record: a YAML/JSON file path or text",
        read_only=True,
    ),
    ParamSpec(
        'discovery_period', 0.2, '', 'wall-clock period of topic discovery [s]', 0.01, 10.0, True
    ),
    ParamSpec(
        'queue_depth',
        10000,
        '',
        'subscription history depth [messages] (rosbag2 uses 10; 10000 holds '
        '10 s of a 1 kHz topic while the process is starved of CPU)',
        1,
        100000,
        True,
    ),
    ParamSpec('overwrite', False, '', 'replace an existing output file', read_only=True),
    ParamSpec(
        'poll_period',
        0.01,
        '',
        'wall-clock period of taking the queued messages [s]; queue_depth '
        'must hold what a topic brings in that time',
        0.001,
        1.0,
        True,
    ),
    ParamSpec('fsync', False, '', 'fsync on every flush (power-loss safety)', read_only=True),
    ParamSpec(
        'stop_grace',
        1.0,
        '',
        'on a stop, keep recording while the command topics still have publishers (the '
        "drivers' last zero current and brake release), at most this long [s, wall]; the "
        'stack stops the recorder last, so this only waits when the graph stops all at once '
        '(a supervisor gone, ros2 launch Ctrl-C)',
        0.0,
        10.0,
        True,
    ),
    # rosbag2's recorder options (ros2 bag record --max-bag-size, ...), with their names
    ParamSpec(
        'max_bag_size',
        0,
        'bytes',
        'split: start the next file of the bag directory once a file has this many bytes '
        '(checked at each flush); 0: no limit',
        0,
        2**62,
        True,
    ),
    ParamSpec(
        'max_bag_duration',
        0.0,
        's',
        'split: start the next file before a message this long (log time) after the '
        "file's first; 0: no limit",
        0.0,
        1e9,
        True,
    ),
    ParamSpec(
        'snapshot_mode',
        False,
        '',
        'keep the last messages in memory (max_cache_size, max_cache_duration) and write them '
        'only on ~/snapshot, one file per snapshot',
        read_only=True,
    ),
    ParamSpec(
        'max_cache_size',
        100 * 1024 * 1024,
        'bytes',
        'snapshot mode: the most message payload kept; 0: no byte limit',
        0,
        2**62,
        True,
    ),
    ParamSpec(
        'max_cache_duration',
        0.0,
        's',
        'snapshot mode: keep the messages of the last this many s (header stamp); 0: no limit',
        0.0,
        1e6,
        True,
    ),
    ParamSpec('start_paused', False, '', 'start paused (~/resume starts writing)', read_only=True),
    ParamSpec(
        'regex',
        '',
        '',
        "also record every topic whose name matches this (re.search); given without 'topics', "
        'it alone chooses',
        read_only=True,
    ),
    ParamSpec(
        'exclude_regex', '', '', 'never record a topic whose name matches this', read_only=True
    ),
    ParamSpec(
        'exclude_topics',
        [''],
        '',
        "never record these topics (relative names resolve in the namespace; '' is none)",
        read_only=True,
    ),
)
# The last words of the drivers as they stop (zero current, brake released): on these topics.
LAST_WORDS = ('motor/torque_setpoint', 'hw/motor/command', 'brake/command', 'hw/servo/command')


class Recorder(RobbitNode):
    """Discovers the requested topics, subscribes raw and writes them to one MCAP file."""

    def __init__(self) -> None:
        super().__init__('recorder')
        self.add_on_set_parameters_callback(self._validate_parameters)
        values = robbit_params.declare_all(self, RECORDER_PARAMETERS)
        topics = values['topics']
        self.flush_period = values['flush_period']
        self.discovery_period = values['discovery_period']
        self.queue_depth = values['queue_depth']
        self.poll_period = values['poll_period']
        self.stop_grace = values['stop_grace']
        self.sim_time = bool(self.get_parameter('use_sim_time').value)
        self._clock_set_ns = None  # the node clock's sim time, set by take_all
        self._owns_clock = self.sim_time and self._own_the_clock()
        self.check_overrides()  # before the file exists: a failed start leaves no bag
        self.bag = self._open_bag(values)

        self.record_all = ALL_TOPICS in topics
        self.include = re.compile(values['regex']) if values['regex'] else None
        self.exclude = re.compile(values['exclude_regex']) if values['exclude_regex'] else None
        if self.include is not None and 'topics' not in self._parameter_overrides:
            topics = []  # the regex alone chooses (rosbag2: -e without --topics)
        self.excluded = {self.resolve_topic_name(t) for t in values['exclude_topics'] if t}
        self.wanted = {
            name
            for name in (self.resolve_topic_name(t) for t in topics if t and t != ALL_TOPICS)
            if self._allowed(name)
        }
        self.paused = bool(values['start_paused'])
        self.paused_messages = 0  # taken while paused: not written (not lost)
        self.pause_log: list[tuple[str, int | None]] = []  # (pause/resume, log time)
        self.splits = 0
        self.snapshots = 0
        self.records: dict[str, dict] = {}  # topic -> subscription, type, QoS, definition
        self.skipped: set[str] = set()
        self.clock_ns: int | None = None
        self.received = 0
        self.unstampable = 0  # messages whose header stamp could not be stored
        self.write_errors = 0  # messages the file did not take (logged, never fatal)
        self.pending: list[tuple[str, bytes, int | None, int]] = []
        self.polled = PolledGroup()
        self._clock_only = None
        if self.sim_time:
            # Follows /clock for log_time until /clock itself is recorded (then that one).
            self._clock_only = self.create_subscription(
                message_class('rosgraph_msgs/msg/Clock'),
                '/clock',
                _never_dispatched,
                QoSProfile(depth=100, reliability=QoSReliabilityPolicy.BEST_EFFORT),
                raw=True,
                callback_group=self.polled,
            )
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(self.discovery_period, self.discover, clock=steady)
        self.create_timer(self.flush_period, self.bag.flush, clock=steady)
        for name, callback in (
            ('~/pause', self._on_pause),
            ('~/resume', self._on_resume),
            ('~/is_paused', self._on_is_paused),
            ('~/split_bagfile', self._on_split),
            ('~/snapshot', self._on_snapshot),
        ):
            self.create_service(Trigger, name, callback)
        chosen = ['every topic'] if self.record_all else sorted(self.wanted)
        if self.include is not None:
            chosen.append(f'topics matching {self.include.pattern!r}')
        self.get_logger().info(
            f'recording to {self.bag.path} ({values["compression"]}, flush every '
            f'{self.flush_period} s, {"sim" if self.sim_time else "system"} time'
            + (f', {self._layout}' if self._layout else '')
            + (', paused' if self.paused else '')
            + '): '
            + ', '.join(chosen)
            + (
                f'; never {self.exclude.pattern!r}, ' + ', '.join(sorted(self.excluded))
                if self.exclude is not None or self.excluded
                else ''
            )
        )
        self.subscribe_expected()
        self.discover()
        # what it wrote and lost, on /diagnostics (the stack's summary reads it, not the log)
        from robbit_common.diagnostics import NodeDiagnostics

        self.diagnostics = NodeDiagnostics(self)
        self.diagnostics.add_values(self.counters)
        self.diagnostics.add_values(self._rosbag2_values)
        self.diagnostics.set_status(self._report_status)

    def _rosbag2_values(self) -> dict:
        """Its rosbag2 features in the report: pause, splits, snapshots, where it writes."""
        values = {
            'paused': 'yes' if self.paused else 'no',
            'paused messages': self.paused_messages,
            'bag': str(self.bag.path),
        }
        if isinstance(self.bag, SplitBagWriter):
            values['file'] = self.bag.current_path.name
            values['splits'] = len(self.bag.files)
        if self.cache is not None:
            values['snapshots'] = self.snapshots
            values['cached messages'] = len(self.cache)
        return values

    def _report_status(self):
        from robbit_common.diagnostics import OK, WARN

        lost = sum(self.losses().values())
        if lost or self.write_errors:
            return WARN, f'lost {lost} messages, {self.write_errors} not written'
        return OK, 'paused' if self.paused else 'recording'

    def counters(self) -> dict:
        """The recorder's report: messages received, written and lost, per topic."""
        losses = self.losses()
        values = {
            'received': self.received,
            'recorder lost': sum(losses.values()),
            'write errors': self.write_errors,
            'unstampable stamps': self.unstampable,
        }
        values.update({f'wrote {t}': n for t, n in sorted(self.bag.counts().items())})
        values.update({f'lost {t}': n for t, n in losses.items()})
        return values

    def _open_bag(self, values: dict) -> McapBagWriter:
        """The output file with its header and the ``robbit`` metadata record, flushed."""
        output, compression = values['output'], values['compression']
        parameters, source = load_run_parameters(values['run_parameters'])
        version = project_version()
        library = (
            f'robbit_recorder/{version["project_version"]} (mcap-python '
            f'{importlib.metadata.version("mcap")})'
        )
        self.cache = None
        self._layout = ''
        split = values['max_bag_size'] or values['max_bag_duration'] or values['snapshot_mode']
        if split or pathlib.Path(output).suffix != '.mcap':
            # a rosbag2 bag directory: <dir>/metadata.yaml + <dir>/<dir>_N.mcap
            bag = SplitBagWriter(
                split_directory(output),
                max_bag_size=values['max_bag_size'],
                max_bag_duration=values['max_bag_duration'],
                compression=compression,
                fsync=values['fsync'],
                overwrite=values['overwrite'],
                library=library,
            )
            limits = [
                f'{values["max_bag_size"]} bytes' if values['max_bag_size'] else '',
                f'{values["max_bag_duration"]:g} s' if values['max_bag_duration'] else '',
            ]
            self._layout = 'bag directory' + (
                ', split every ' + ' or '.join(x for x in limits if x) if any(limits) else ''
            )
            if values['snapshot_mode']:
                self.cache = SnapshotCache(values['max_cache_size'], values['max_cache_duration'])
                self._layout += (
                    f', snapshot mode (cache {values["max_cache_size"]} bytes'
                    + (
                        f', {values["max_cache_duration"]:g} s'
                        if values['max_cache_duration']
                        else ''
                    )
                    + ')'
                )
        else:
            bag = McapBagWriter(
                output,
                compression=compression,
                fsync=values['fsync'],
                overwrite=values['overwrite'],
                library=library,
            )
        recorder_params = {
            'output': output,
            'topics': list(values['topics']),
            'flush_period': self.flush_period,
            'compression': compression,
            'queue_depth': self.queue_depth,
            'poll_period': self.poll_period,
            'use_sim_time': self.sim_time,
            'namespace': self.get_namespace(),
            **{
                k: values[k]
                for k in (
                    'max_bag_size',
                    'max_bag_duration',
                    'snapshot_mode',
                    'max_cache_size',
                    'max_cache_duration',
                )
            },
        }
        record = (
            {'every_file': True} if isinstance(bag, SplitBagWriter) else {}
        )  # each file of a directory describes the run
        bag.add_metadata(
            'robbit',
            {
                'project': 'robbit',
                **version,
                'run_name': pathlib.Path(output).stem,
                'started_utc': datetime.datetime.now(datetime.UTC).isoformat(),
                'parameters': json.dumps(parameters, sort_keys=True, default=str),
                'parameters_source': source,
                'recorder': json.dumps(recorder_params, sort_keys=True),
            },
            **record,
        )
        bag.flush()
        return bag

    def _validate_parameters(self, params):
        for param in params:
            if param.name == 'compression' and param.value not in COMPRESSIONS:
                return SetParametersResult(
                    successful=False,
                    reason=f'compression must be one of {sorted(COMPRESSIONS)}',
                )
            if param.name == 'output' and not str(param.value).strip():
                return SetParametersResult(successful=False, reason='output must be a path')
            if param.name in ('regex', 'exclude_regex') and param.value:
                try:
                    re.compile(param.value)
                except re.error as error:
                    return SetParametersResult(
                        successful=False, reason=f'{param.name} {param.value!r}: {error}'
                    )
        names = {p.name: p.value for p in params}
        if names.get('snapshot_mode') and not (
            self._value_of('max_cache_size', names) or self._value_of('max_cache_duration', names)
        ):
            return SetParametersResult(
                successful=False,
                reason='snapshot_mode needs max_cache_size or max_cache_duration > 0',
            )
        return SetParametersResult(successful=True)

    def _own_the_clock(self) -> bool:
        """Keep rclpy's TimeSource /clock subscription out of the executor: it dispatched it,
        one pass (~0.3-1 ms of CPU here) per /clock message, the largest share of the
        recorder's CPU at 1 kHz. The recorder takes /clock itself anyway (take_all) and sets
        the node clock from it, so node.now() stays the sim time. The subscription stays (in a
        group no executor runs): destroying it raced the stack's count of /clock subscribers,
        for which the sim waits. False when this rclpy has no such subscription (then
        TimeSource keeps the clock)."""
        source = getattr(self, '_time_source', None)
        subscription = getattr(source, '_clock_sub', None)
        if subscription is None:
            return False
        subscription.callback_group = PolledGroup()
        return True

    def _value_of(self, name: str, changes: dict):
        """A parameter's value in a change set, else its override, else its default."""
        if name in changes:
            return changes[name]
        override = getattr(self, '_parameter_overrides', {}).get(name)
        if override is not None:
            return override.value
        return next(spec.default for spec in RECORDER_PARAMETERS if spec.name == name)

    def _allowed(self, name: str) -> bool:
        """Not excluded by exclude_topics or exclude_regex."""
        return name not in self.excluded and not (
            self.exclude is not None and self.exclude.search(name)
        )

    def _selected(self, name: str) -> bool:
        """Whether a discovered topic is recorded (topics, '*', regex; minus the exclusions)."""
        if name in self.wanted:
            return True
        if not self._allowed(name) or name in _NEVER_RECORDED:
            return False
        return self.record_all or (self.include is not None and bool(self.include.search(name)))

    # -- services -----------------------------------------------------------------------------

    def _now_ns(self) -> int | None:
        """The recorder's log time now: the sim clock it follows, else system time."""
        return self.clock_ns if self.sim_time else time.time_ns()

    def _on_pause(self, request, response):
        self.take_all()  # what arrived before the call is written
        if not self.paused:
            self.paused = True
            self.pause_log.append(('pause', self._now_ns()))
        response.success = True
        response.message = f'paused at log time {_seconds(self._now_ns())}'
        self.get_logger().info(f'~/pause: {response.message}')
        return response

    def _on_resume(self, request, response):
        self.take_all()  # what arrived during the pause is left out
        if self.paused:
            self.paused = False
            self.pause_log.append(('resume', self._now_ns()))
        response.success = True
        response.message = f'recording from log time {_seconds(self._now_ns())}'
        self.get_logger().info(f'~/resume: {response.message}')
        return response

    def _on_is_paused(self, request, response):
        response.success = self.paused  # rosbag2's IsPaused.paused
        response.message = 'paused' if self.paused else 'recording'
        return response

    def _on_split(self, request, response):
        if not isinstance(self.bag, SplitBagWriter):
            response.success = False
            response.message = (
                f'{self.bag.path} is one file: give output a directory name (no .mcap), '
                'max_bag_size, max_bag_duration or snapshot_mode for a bag that splits'
            )
            return response
        self.take_all()  # what has arrived goes into the file being closed
        closed = self.bag.split()
        self.splits += 1
        response.success = True
        response.message = f'closed {closed.name}; now writing {self.bag.current_path.name}'
        self.get_logger().info(f'~/split_bagfile: {response.message}')
        return response

    def _on_snapshot(self, request, response):
        if self.cache is None:
            response.success = False
            response.message = 'not in snapshot mode (snapshot_mode:=true)'
            return response
        self.take_all()
        now = self._now_ns()
        path, count = self.bag.snapshot(self.cache, now)
        self.snapshots += 1
        response.success = True
        response.message = f'wrote {count} messages up to log time {_seconds(now)} to {path}'
        self.get_logger().info(f'~/snapshot: {response.message}')
        return response

    # -- discovery ----------------------------------------------------------------------------

    def subscribe_expected(self) -> None:
        """Subscribe the docs/design.md §4 topics at once, before their publishers appear.

        Discovery alone (rosbag2's way) misses what a publisher sends in the ~0.2-0.5 s before
        the recorder notices it; the stack starts publishing at once. The expected QoS is
        docs/design.md §4's; discover() replaces a subscription whose type or QoS the real
        publishers do not match.
        """
        for relative, (type_name, reliability, durability) in EXPECTED_TOPICS.items():
            name = self.resolve_topic_name(relative)
            if name in self.wanted or (self.include is not None and self._selected(name)):
                self._subscribe(name, type_name, reliability, durability)

    def discover(self) -> None:
        self._report_matches()
        for name, types in self.get_topic_names_and_types():
            if name in self.skipped:
                continue
            if not self._selected(name):
                continue
            record = self.records.get(name)
            count = self.count_publishers(name)
            if record is not None and count == record['publishers_seen']:
                continue  # nothing new on this topic
            publishers = self.get_publishers_info_by_topic(name)
            if not publishers:
                continue  # only subscribers so far: no offers to adapt to, no data to record
            if len(types) > 1:
                self.get_logger().warning(
                    f'{name} has several types {types}; recording {types[0]}'
                )
            offers = [offered_qos(info) for info in publishers]
            adapted = adapt_qos_to_offers(offers)
            if record is not None and record['type'] != types[0]:
                self.get_logger().error(
                    f'not recording {name}: published as {types[0]}, expected {record["type"]}'
                )
                self.destroy_subscription(record['subscription'])
                del self.records[name]
                self.skipped.add(name)
                continue
            if record is not None and (
                not _compatible(record, adapted) or self._may_upgrade(name, record, adapted)
            ):
                # Incompatible: nothing would arrive. Weaker than offered and nothing matched
                # yet: upgrade, with nothing in flight to lose and no duplicates.
                self.get_logger().warning(
                    f'{name}: publishers offer {adapted["reliability"]}/{adapted["durability"]}, '
                    f'not {record["reliability"]}/{record["durability"]}; resubscribing'
                )
                self.destroy_subscription(record['subscription'])
                record = None
            if record is None:
                record = self._subscribe(
                    name, types[0], adapted['reliability'], adapted['durability']
                )
                if record is None:
                    continue
            record['publishers_seen'] = count
            if name not in self.bag.topics:
                self._register(name, publishers)

    def _may_upgrade(self, name: str, record: dict, adapted: dict) -> bool:
        """Whether a compatible but weaker subscription can be replaced by a stricter one.

        Only while it has matched no publisher and taken nothing. A matched reader may hold or
        be about to receive messages that its replacement, volatile and not yet matched, would
        never see: the first messages of a run. It is kept then (a best-effort reader on a
        reliable writer still gets everything the transport delivers) and that is logged once.
        """
        if not _stricter(adapted, record):
            return False
        if record['received'] == 0 and record['subscription'].get_publisher_count() == 0:
            return True
        if not record['kept_weaker']:
            record['kept_weaker'] = True
            self.get_logger().info(
                f'{name}: publishers offer {adapted["reliability"]}/{adapted["durability"]}; '
                f'keeping the matched {record["reliability"]}/{record["durability"]} '
                'subscription (resubscribing would lose what is in flight)'
            )
        return False

    def _report_matches(self) -> None:
        """Log when a subscription's matched publishers change (the reader side of a match).

        A publisher may see the recorder matched before the recorder's reader has matched it,
        and a volatile reader drops what was written before its side matched; whoever must
        not lose the first messages can wait for this line.
        """
        for name, record in self.records.items():
            matched = record['subscription'].get_publisher_count()
            if matched != record['matched']:
                record['matched'] = matched
                self.get_logger().info(f'matched {matched} publisher(s) on {name}')

    def _subscribe(self, name: str, type_name: str, reliability: str, durability: str):
        try:
            msg_type = message_class(type_name)
            definition = message_definition(type_name)
        except (ImportError, AttributeError, LookupError, ValueError) as error:
            self.get_logger().error(f'not recording {name}: {error}')
            self.skipped.add(name)
            return None
        qos = QoSProfile(
            history=QoSHistoryPolicy.KEEP_LAST,
            depth=self.queue_depth,
            reliability=QoSReliabilityPolicy.RELIABLE
            if reliability == 'reliable'
            else QoSReliabilityPolicy.BEST_EFFORT,
            durability=QoSDurabilityPolicy.TRANSIENT_LOCAL
            if durability == 'transient_local'
            else QoSDurabilityPolicy.VOLATILE,
        )
        stamped = has_header_first(definition)
        is_clock = self.sim_time and name == '/clock'
        subscription = self.create_subscription(
            msg_type, name, _never_dispatched, qos, raw=True, callback_group=self.polled
        )
        record = {
            'subscription': subscription,
            'type': type_name,
            'definition': definition,
            'reliability': reliability,
            'durability': durability,
            'publishers_seen': -1,
            'matched': 0,
            'received': 0,
            'lost': 0,  # gaps in the publisher's sequence numbers (one publisher only)
            'kept_weaker': False,  # stricter offers seen and logged, subscription kept
            'last_sequence': None,
            'last_log_time': 0,  # a topic's log times never go back (see _write)
            'msg_type': msg_type,
            'stamped': stamped,
            'is_clock': is_clock,
        }
        self.records[name] = record
        if is_clock and self._clock_only is not None:
            self.destroy_subscription(self._clock_only)
            self._clock_only = None
        return record

    def _register(self, name: str, publishers) -> None:
        """The topic's channel, with the offers and type hash of its publishers."""
        record = self.records[name]
        offers = [offered_qos(info) for info in publishers]
        hashes = {str(info.topic_type_hash) for info in publishers}
        self.bag.add_topic(
            name,
            record['type'],
            offers,
            topic_type_hash=hashes.pop() if len(hashes) == 1 else None,
            definition=record['definition'],
        )
        self.get_logger().info(
            f'recording {name} [{record["type"]}] {record["reliability"]}/'
            f'{record["durability"]} ({len(publishers)} publisher(s))'
        )

    # -- messages -----------------------------------------------------------------------------

    def _advance_clock(self, stamp: int | None) -> None:
        if stamp is None:
            return
        first = self.clock_ns is None
        self.clock_ns = stamp if first else max(self.clock_ns, stamp)
        if first and self.pending:
            for name, payload, source, sequence in self.pending:
                self._write(name, payload, stamp, source, sequence)
            self.get_logger().info(
                f'clock started at {stamp * 1e-9:.3f} s: wrote {len(self.pending)} message(s) '
                'received before it with that log time'
            )
            self.pending.clear()

    def _count_sequence(self, record: dict, sequence) -> int:
        """The publisher's sequence number (0 if unknown); counts the gaps before it."""
        if not sequence:
            return 0
        last = record['last_sequence']
        if last is not None and record['publishers_seen'] == 1 and sequence > last + 1:
            record['lost'] += sequence - last - 1
        if last is None or sequence > last:
            record['last_sequence'] = sequence
        return sequence

    def _on_message(self, name, data, info, stamped, is_clock) -> None:
        self.received += 1
        record = self.records[name]
        record['received'] += 1
        if name not in self.bag.topics:  # a message before discovery saw its publisher
            self._register(name, self.get_publishers_info_by_topic(name))
        sequence = self._count_sequence(record, info.get('publication_sequence_number'))
        source = leading_stamp_ns(data) if stamped else None
        if not self.sim_time:
            self._write(name, data, info['received_timestamp'], source, sequence)
            return
        if is_clock:
            self._advance_clock(source)
        if self.clock_ns is None:
            self.pending.append((name, bytes(data), source, sequence))
            return
        log_time = self.clock_ns
        if source is not None and log_time < source <= log_time + FUTURE_STAMP_NS:
            # a sim-time stamp is never later than its arrival: the later of the two is the
            # better receive time (and does not depend on the order topics are taken in)
            log_time = source
        self._write(name, data, log_time, source, sequence)

    def _write(self, name, data, log_time: int, source: int | None, sequence: int) -> None:
        """One message into the file; a time it cannot store is replaced, never fatal.

        A topic's log times never go back: a message received after another is not logged
        before it, even when its stamp is older (a stamp running ahead of a 100 Hz /clock, then
        a clock that jumped back): time-ordered readers see each topic in arrival order."""
        record = self.records[name]
        if log_time < record['last_log_time']:
            log_time = record['last_log_time']
        else:
            record['last_log_time'] = log_time
        if self.paused:
            self.paused_messages += 1
            return
        publish_time = log_time if source is None else source
        if not 0 <= publish_time <= UINT64_MAX:
            self.unstampable += 1
            self.get_logger().warning(
                f'{name}: header stamp {publish_time} ns cannot be stored: publish_time = '
                f'log_time ({self.unstampable} so far)',
                throttle_duration_sec=5.0,
            )
            publish_time = log_time
        try:
            if self.cache is None:
                self.bag.write(name, data, log_time, publish_time, sequence & 0xFFFFFFFF)
            else:
                self.cache.add(name, bytes(data), log_time, publish_time, sequence & 0xFFFFFFFF)
        except Exception as error:  # a bad message must not end the recording
            self.write_errors += 1
            self.get_logger().error(
                f'{name}: message not written ({self.write_errors} so far): {error}',
                throttle_duration_sec=5.0,
            )

    def take_all(self) -> int:
        """Take what is queued in every subscription now (/clock first); returns the count."""
        total = 0
        if self._clock_only is not None:
            for data in take_all(self._clock_only, TAKE_LIMIT):
                self._advance_clock(leading_stamp_ns(data))
        records = sorted(self.records.items(), key=lambda item: not item[1]['is_clock'])
        for name, record in records:
            stamped, is_clock = record['stamped'], record['is_clock']
            for data, info in take_all(record['subscription'], TAKE_LIMIT, raw=True):
                self._on_message(name, data, info, stamped, is_clock)
                total += 1
        if self._owns_clock and self.clock_ns is not None and self.clock_ns != self._clock_set_ns:
            self._clock_set_ns = self.clock_ns
            self.get_clock().set_ros_time_override(
                Time(nanoseconds=self.clock_ns, clock_type=ClockType.ROS_TIME)
            )
        return total

    def linger(self, executor) -> None:
        """After a stop request: record on while the drivers still publish on the command
        topics (they are stopping too and send their zero current and brake release), at most
        ``stop_grace`` s; a graph stopped all at once then ends its bag with those commands."""
        end = time.monotonic() + self.stop_grace
        topics = [self.resolve_topic_name(t) for t in LAST_WORDS]
        waited = False
        while time.monotonic() < end and any(self.count_publishers(t) for t in topics):
            waited = True
            executor.spin_once(timeout_sec=self.poll_period)
            self.take_all()
        if waited:
            still = [t for t in topics if self.count_publishers(t)]
            late = f' (after {self.stop_grace:g} s still: {", ".join(still)})' if still else ''
            self.get_logger().info(
                'stopping: recorded the command topics until their publishers went' + late
            )

    def drain(self) -> int:
        """Take everything still queued in the subscriptions (after the spin loop ended)."""
        total = 0
        while True:
            taken = self.take_all()
            total += taken
            if not taken:
                return total

    def losses(self) -> dict[str, int]:
        """Messages missing per topic (publisher sequence gaps), topics with losses only."""
        return {name: r['lost'] for name, r in sorted(self.records.items()) if r['lost']}

    def close(self) -> dict[str, int]:
        """Write what is held, finish the file; returns the per-topic counts."""
        if self.pending:  # the clock never started: header stamps are the best time we have
            for name, payload, source, sequence in sorted(self.pending, key=lambda p: p[2] or 0):
                self._write(name, payload, max(source or 0, 0), source, sequence)
            self.pending.clear()
        losses = self.losses()
        health = {
            'lost_messages': json.dumps(losses, sort_keys=True),
            'lost_total': str(sum(losses.values())),
            'unstampable_messages': str(self.unstampable),
            'write_errors': str(self.write_errors),
            'paused_messages': str(self.paused_messages),
            'pauses': json.dumps(self.pause_log),
            'splits': str(self.splits),
            'snapshots': str(self.snapshots),
        }
        self.bag.add_metadata('robbit_recorder', health)
        custom = {'recorder': 'robbit_bringup/recorder', **health}
        if isinstance(self.bag, SplitBagWriter):
            if self.cache is not None and len(self.cache):
                self.get_logger().info(
                    f'snapshot mode: {len(self.cache)} messages in the cache were not asked for '
                    '(no ~/snapshot since): not written'
                )
            self.bag.close(custom_data=custom, drop_empty_last=self.cache is not None)
        else:
            self.bag.close(custom_data=custom)
        return self.bag.counts()


def _seconds(ns: int | None) -> str:
    return 'unknown (no clock yet)' if ns is None else f'{ns * 1e-9:.6f} s'


def main(args=None) -> int:
    """Spin until SIGINT/SIGTERM, drain what already arrived, finish the file.

    rclpy's own signal handlers would shut the context down at once and drop the samples still
    queued in the subscriptions; here a signal only ends the loop, the queues are drained, and
    the file is finished before shutdown.
    """
    try:
        robbit_params.init('recorder', args, signal_handler_options=SignalHandlerOptions.NO)
    except STARTUP_ERRORS as error:
        startup_failed('recorder', error)
    stop = stop_on_signals()
    node = None
    status = 0
    try:
        node = Recorder()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while not stop.is_set() and rclpy.ok():
            # timers (discovery, flush) and services; the messages are taken in batches
            executor.spin_once(timeout_sec=node.poll_period)
            node.take_all()
        node.linger(executor)  # the drivers' last commands, when they stop with us
        # Drain: what DDS already holds (every sample the publishers saw acknowledged), then
        # once more after a moment for samples still in flight.
        node.drain()
        executor.spin_once(timeout_sec=0.1)
        node.drain()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (*STARTUP_ERRORS, FileExistsError, OSError, ValueError) as error:
        # one FATAL line: the stack shows it on screen
        rclpy.logging.get_logger('recorder').fatal(f'recorder: {error}')
        status = 1
    finally:
        if node is not None:
            counts = node.close()
            total = sum(counts.values())
            listing = ', '.join(f'{t} {n}' for t, n in sorted(counts.items())) or 'no topics'
            node.get_logger().info(f'wrote {total} messages to {node.bag.path}: {listing}')
            losses = node.losses()
            if losses:
                listing = ', '.join(f'{t} {n}' for t, n in losses.items())
                node.get_logger().warning(
                    f'lost {sum(losses.values())} messages (publisher sequence gaps): {listing}'
                )
            else:
                node.get_logger().info('lost 0 messages (publisher sequence numbers complete)')
            report = getattr(node, 'diagnostics', None)
            if report is not None:
                from robbit_common.supervision import supervisor_gone

                # the final counts, for the stack (nobody to wait for if it died)
                report.publish(wait=0.0 if supervisor_gone() else 0.3, final=True)
            node.destroy_node()
        rclpy.try_shutdown()
    return status


if __name__ == '__main__':
    sys.exit(main())
