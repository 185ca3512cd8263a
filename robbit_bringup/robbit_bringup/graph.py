"""The Robbit node graph (docs/design.md §3) as data, shared by `stack` and the launch file.

The topics themselves (names, types, QoS) are the contract of ``robbit_common.topics``.

Each node is a separate process started from its installed executable, in the /robbit
namespace, with the one parameter file and `use_sim_time` (all but the sim, which is the
/clock). `publishes`/`subscribes` list the topics each node must have matched before a run
starts: `stack` waits for exactly these counts instead of sleeping.
"""

from __future__ import annotations

from collections import Counter
import contextlib
import copy
from dataclasses import dataclass
import os

import yaml

from robbit_common import topics
from robbit_common.ros_args import format_parameter

NAMESPACE = topics.NAMESPACE
# The nodes on the sample -> brake path: in realtime pacing the stack starts them with real-time
# scheduling (SCHED_FIFO CONTROL_RT_PRIORITY, else nice CONTROL_NICE, when the user may) so that
# on a loaded host the recorder, mocap, the view and other programs wait for them, not the other
# way round.
CONTROL_PATH = frozenset(
    ('sim_node', 'motor_driver', 'brake_trigger', 'epos2_emulator', 'servo_emulator')
)
CONTROL_RT_PRIORITY = 10  # SCHED_FIFO, realtime pacing (low among RT: below kernel threads)
CONTROL_NICE = -10  # the fallback without the right to SCHED_FIFO
# [s of sim time] the control path is raised this far into the run, not at its start: with
# SCHED_FIFO from the start, 2 of 8 (and 4 of 8) realtime runs lost ~0.3 s of /clock and
# samples in motor_driver and brake_trigger early in the run (a watchdog and a stale-encoder
# trip); some thread of the FIFO processes ran that long without blocking. At normal priority
# until here: 0 of 10.
PRIORITY_AFTER = 1.0


def cpu_placement(available=None, taken=()) -> tuple[int, frozenset] | None:
    """(the control path's CPU, every other CPU) of the CPUs this process may use, or None on
    a single CPU or when every CPU already carries another stack's control path (``taken``).

    The 1 kHz chain (sim_node -> motor_driver -> brake_trigger and back) runs on one CPU, the
    rest of the graph (recorder, mocap, gait metrics, the view, the stack) on the others. A
    virtual host takes a vCPU away for tens of ms at a time (the hypervisor's steal): spread
    over two CPUs, the chain lost one link while the others ran on, the sim's samples went
    unanswered and the watchdogs tripped (63 trips at 10.7 % steal, issue 22); on one CPU
    a descheduling freezes the whole chain at once, sim time included, and nothing trips (the
    sim catches the time up, robbit_sim.realtime). The highest free CPU (CPU 0 takes most
    device interrupts); a second stack on the host takes the next one down (the stack claims
    its CPU with a lock file), so two runs at SCHED_FIFO never share one CPU. Measured in
    docs/design.md ("Changes").
    """
    cpus = frozenset(os.sched_getaffinity(0) if available is None else available)
    free = sorted(cpus - set(taken))
    if len(cpus) < 2 or not free:
        return None
    control = free[-1]
    return control, cpus - {control}


SERIAL_ENCODER_TIMEOUT = 0.1  # [s] brake_trigger encoder_timeout over the serial EPOS2 link

# Topics of the stack and what the recorder and the view take: the contract in robbit_common.
RECORDED_TOPICS = topics.RECORDED_TOPICS
VIEW_TOPICS = topics.VIEW_TOPICS


@dataclass(frozen=True)
class NodeSpec:
    """One node of the graph: where its executable is and what it must be connected to."""

    name: str
    package: str
    executable: str
    publishes: tuple[str, ...] = ()
    subscribes: tuple[str, ...] = ()
    use_sim_time: bool = True
    parameters: tuple[tuple[str, object], ...] = ()  # per-run overrides on top of the YAML


def sim_graph(
    record: bool = True,
    hardware: str = 'sim',
    ports: dict | None = None,
    view_port: int | None = None,
):
    """The nodes of a simulated run, in start order (the sim, the clock source, last).

    view_port: also start the live Foxglove view serving on that port (None: no view).

    hardware: 'sim' — drivers and sim talk over the hw/* topics; 'emulated' — the drivers use
    their serial transports against device emulators on pseudo-terminals, which bridge to the
    sim's hw/* topics. `ports` maps 'epos2'/'servo' to the device paths for 'emulated'.
    """
    if hardware not in ('sim', 'emulated'):
        raise ValueError(
            f"hardware must be 'sim' or 'emulated' for a simulated run, not {hardware!r}"
        )
    nodes = []
    if record:
        nodes.append(NodeSpec('recorder', 'robbit_bringup', 'recorder', (), RECORDED_TOPICS))
    if hardware == 'sim':
        motor = NodeSpec(
            'motor_driver',
            'robbit_control',
            'motor_driver',
            ('encoder', 'motor/state', 'hw/motor/command'),
            ('motor/torque_setpoint', 'hw/motor/feedback'),
        )
        brake = NodeSpec(
            'brake_trigger',
            'robbit_control',
            'brake_trigger',
            ('motor/torque_setpoint', 'brake/command', 'brake/events', 'hw/servo/command'),
            ('encoder',),
        )
        nodes += [motor, brake]
    else:
        ports = ports or {}
        nodes += [
            NodeSpec(
                'epos2_emulator',
                'robbit_sim',
                'epos2_emulator',
                ('hw/motor/command',),
                ('hw/motor/feedback',),
                use_sim_time=False,  # stamps come from the feedback it serves, no /clock needed
                parameters=(('link_path', ports['epos2']),),
            ),
            NodeSpec(
                'servo_emulator',
                'robbit_sim',
                'servo_emulator',
                ('hw/servo/command',),
                (),
                parameters=(('link_path', ports['servo']),),
            ),
            NodeSpec(
                'motor_driver',
                'robbit_control',
                'motor_driver',
                ('encoder', 'motor/state'),
                ('motor/torque_setpoint',),
                parameters=(('transport', 'epos2'), ('port', ports['epos2'])),
            ),
            NodeSpec(
                'brake_trigger',
                'robbit_control',
                'brake_trigger',
                ('motor/torque_setpoint', 'brake/command', 'brake/events'),
                ('encoder',),
                # encoder samples come at the EPOS2 cycle rate (a few ms on the emulator, 10-20 ms
                # on the robot's RS232, more on a loaded host), not every 1 ms: 20 ms would be
                # only a few cycles and flag normal jitter as a stale encoder.
                parameters=(
                    ('servo_link', 'serial'),
                    ('servo_port', ports['servo']),
                    ('encoder_timeout', SERIAL_ENCODER_TIMEOUT),
                    # a setpoint per sample: samples come only every ~10 ms over the link, and
                    # a 20 ms heartbeat on top of a stalled transaction tripped the watchdog
                    ('setpoint_heartbeat', 0.0),
                ),
            ),
        ]
    nodes.append(
        NodeSpec('mocap_node', 'robbit_sim', 'mocap_node', ('mocap/pose',), ('sim/state',))
    )
    nodes.append(
        NodeSpec(
            'gait_metrics',
            'robbit_analysis',
            'gait_metrics',
            ('gait/metrics',),
            ('sim/state', 'mocap/pose', 'brake/events'),
        )
    )
    if view_port is not None:
        nodes.append(
            NodeSpec(
                'view',
                'robbit_analysis',
                'view',
                (),
                VIEW_TOPICS,
                use_sim_time=False,
                parameters=(('port', int(view_port)),),
            )
        )
    subscribes = ('hw/motor/command', 'hw/servo/command')
    # emulated: the Arduino emulator already holds a new pulse width to the next 20 ms servo
    # frame (wall clock) before it reaches hw/servo/command; the sim must not add a second one.
    sim_parameters = (('servo.frame_period', 0.0),) if hardware == 'emulated' else ()
    nodes.append(
        NodeSpec(
            'sim_node',
            'robbit_sim',
            'sim_node',
            ('/clock', 'hw/motor/feedback', 'sim/state', 'sim/paused'),
            subscribes,
            use_sim_time=False,
            parameters=sim_parameters,
        )
    )
    return nodes


def all_nodes() -> list[NodeSpec]:
    """Every node the stack can start, in any configuration (--hardware sim or emulated,
    --view): what a parameter file may hold sections for."""
    nodes = {}
    for hardware, ports in (('sim', None), ('emulated', {'epos2': '', 'servo': ''})):
        for node in sim_graph(record=True, hardware=hardware, ports=ports, view_port=0):
            nodes.setdefault(node.name, node)
    return list(nodes.values())


def pacing_parameters(pacing: str, realtime_factor: float = 1.0) -> dict[str, dict]:
    """Per-node parameters a pacing mode needs, on top of the YAML (stack and launch file).

    The sim gets the pacing. Lockstep also makes both drivers answer every sample
    (heartbeat 0): the sim waits for a motor command stamped with each sample, so a setpoint
    held back until it changes would stall it. Realtime and max pacing keep the YAML's
    send-on-change heartbeats.
    """
    out = {'sim_node': {'pacing': pacing, 'realtime_factor': float(realtime_factor)}}
    if pacing == 'lockstep':
        # ... and turns the wall-time watchdogs off: a lockstep clock waits for the slowest
        # node by design, so a pause in wall time is no fault there.
        out['brake_trigger'] = {'setpoint_heartbeat': 0.0, 'encoder_wall_timeout': 0.0}
        out['motor_driver'] = {'command_heartbeat': 0.0, 'watchdog_wall_timeout': 0.0}
    return out


def expected_endpoints(nodes) -> tuple[Counter, Counter]:
    """(publishers per fully qualified topic, subscribers per fully qualified topic)."""
    publishers, subscribers = Counter(), Counter()
    for node in nodes:
        for topic in node.publishes:
            publishers[qualify(topic)] += 1
        for topic in node.subscribes:
            subscribers[qualify(topic)] += 1
    return publishers, subscribers


def qualify(topic: str) -> str:
    return topic if topic.startswith('/') else f'{NAMESPACE}/{topic}'


def ros_arguments(node: NodeSpec, params_file: str | None, overrides=()) -> list[str]:
    """The `--ros-args` part of a node's command line."""
    args = ['--ros-args', '-r', f'__ns:={NAMESPACE}', '-r', f'__node:={node.name}']
    if params_file:
        args += ['--params-file', os.fspath(params_file)]
    args += ['-p', f'use_sim_time:={"true" if node.use_sim_time else "false"}']
    for key, value in (*node.parameters, *overrides):
        args += ['-p', f'{key}:={format_parameter(value)}']
    return args


def effective_parameters(config: dict, nodes, overrides: dict) -> dict:
    """The run's parameter file as the nodes get it: ``config`` (a parsed ``--params-file``)
    with each node's per-run parameters and ``-p`` overrides applied (dotted names nested).

    The recorder writes this into the bag (the ``robbit`` record), so a bag says what every
    node ran with, pacing and ``-p`` values included; the analysis and the identification
    read the robot and the timing from it."""
    out = copy.deepcopy(config) if config else {}
    for node in nodes:
        key = f'{NAMESPACE}/{node.name}'
        section = out.setdefault(key, {}).setdefault('ros__parameters', {})
        section['use_sim_time'] = node.use_sim_time
        for name, value in (*node.parameters, *overrides.get(node.name, ())):
            if isinstance(value, str):
                with contextlib.suppress(yaml.YAMLError):
                    value = yaml.safe_load(value)
            where = section
            *parents, leaf = name.split('.')
            for part in parents:
                where = where.setdefault(part, {})
            where[leaf] = value
    return out
