"""A lockstep run of the stack in one process, written as a bag: for the identification's
benches (many runs) and its fast tests.

The same cores the nodes run, in the order the lockstep graph runs them, without DDS: sim_node's
`SimulatedHardware` (physics, EPOS2, servo), motor_driver's `MotorController` and `MotorModel`
(torque -> current, counts -> encoder), brake_trigger's `BrakeLogic` around its cycle
(`make_cycle`), mocap_node's `SimulatedMocap` on the 250 Hz ground truth. At boundary n the sim
applies the motor and servo commands that answer sample n − ``lockstep_command_delay``
(sim_node's lockstep rule), then steps. The bag holds the topics a lockstep stack run records
for the fit (mocap/pose, encoder, hw/motor/feedback, hw/motor/command, hw/servo/command,
motor/torque_setpoint, brake/events) and sim/state at 250 Hz for checking, with the run's
effective parameters in the ``robbit`` record as the stack writes them.

Not a replacement for the stack (tests/test_identify_stack.py fits a real stack run): it is
the stack's arithmetic at the speed of one process, ~2 s for 20 s of sim time.
"""

from __future__ import annotations

import json
import math
import pathlib

import numpy as np

from robbit_common import robot

NS = 1_000_000_000
STATE_EVERY = 4  # sim/state and the mocap's truth at 250 Hz (the demo config)

# brake_trigger's cycle parameters as robbit.yaml sets them (the node declares the rest).
CONTROL_DEFAULTS = {
    'torque': 0.16,
    'impulse_limit': 0.059,
    'hold_time': 0.1,
    'release_delay': 0.08,
    'torque_reference': 'motor',
    'trigger': 'compensated',
    'servo_travel_time': 0.057,
    'servo_latency': 0.002,
    'encoder_delay': 0.0025,
    'torque_delay': 0.0025,
    'ramp_window': 0.015,
}


def _sim_values(overrides: dict) -> dict:
    from robbit_sim.sim_params import SIM_SPECS, defaults

    values = defaults(SIM_SPECS)
    values.update(overrides)
    return values


def _mocap_values(overrides: dict) -> dict:
    from robbit_sim.sim_params import MOCAP_SPECS, defaults

    values = defaults(MOCAP_SPECS)
    values.update(overrides)
    return values


def _nested(values: dict) -> dict:
    out: dict = {}
    for name, value in values.items():
        where = out
        *parents, leaf = name.split('.')
        for part in parents:
            where = where.setdefault(part, {})
        where[leaf] = value
    return out


def run(
    path=None,
    duration: float = 20.0,
    *,
    sim: dict | None = None,
    mocap: dict | None = None,
    control: dict | None = None,
    lockstep_command_delay: int = 4,
) -> ClosedLoopRun:
    """One lockstep run (a `ClosedLoopRun`); with ``path``, also written as a bag there.

    ``sim``: sim_node parameter overrides ('physics.body_inertia': ...), ``mocap``: mocap_node's
    ('seed', 'stamp', ...), ``control``: brake_trigger's ('torque', 'impulse_limit', ...)."""
    from robbit_control.brake_logic import BrakeLogic
    from robbit_control.lock_prediction import CompensationParams, make_cycle
    from robbit_control.motor import MotorController, MotorLimits, MotorModel, flywheel_torque
    from robbit_control.msi import MsiParams, impulse_gain
    from robbit_sim.hardware import build_hardware
    from robbit_sim.mocap import SimulatedMocap

    sim_values = _sim_values({'pacing': 'lockstep', **(sim or {})})
    sim_values['lockstep_command_delay'] = lockstep_command_delay
    mocap_values = _mocap_values(mocap or {})
    ctl = {**CONTROL_DEFAULTS, **(control or {})}
    hw = build_hardware(sim_values)
    period_ns = hw.period_ns
    gear = robot.GEAR_RATIO
    motor = MotorController(
        MotorModel(gear, robot.TORQUE_CONSTANT, robot.COUNTS_PER_REVOLUTION, 1),
        MotorLimits(flywheel_torque(0.5, 'motor', gear), 5.0),
    )
    params = MsiParams(
        torque=flywheel_torque(ctl['torque'], ctl['torque_reference'], gear),
        impulse_limit=ctl['impulse_limit'],
        hold_time=ctl['hold_time'],
        release_delay=ctl['release_delay'],
        impulse_gain=impulse_gain(robot.BODY_INERTIA, robot.FLYWHEEL_INERTIA),
    )
    compensation = CompensationParams(
        servo_travel_time=ctl['servo_travel_time'],
        servo_frame_period=robot.SERVO_FRAME_PERIOD,
        servo_latency=ctl['servo_latency'],
        encoder_delay=ctl['encoder_delay'],
        torque_delay=ctl['torque_delay'],
        ramp_window=ctl['ramp_window'],
        inertia_flywheel=robot.FLYWHEEL_INERTIA,
    )
    logic = BrakeLogic(make_cycle(ctl['trigger'], params, compensation))
    engage_us, release_us = robot.SERVO_ENGAGE_PULSE_US, robot.SERVO_RELEASE_PULSE_US
    camera = SimulatedMocap(
        **{
            k: mocap_values[k]
            for k in (
                'rate', 'latency', 'frame_jitter', 'position_noise_std', 'angle_noise_std',
                'dropout_probability', 'dropout_mean_length', 'single_frame_loss', 'seed',
            )
        },
        stamp=mocap_values.get('stamp', 'exposure'),
    )  # fmt: skip
    config = {
        '/robbit/sim_node': {'ros__parameters': _nested(sim_values)},
        '/robbit/mocap_node': {'ros__parameters': mocap_values},
        '/robbit/brake_trigger': {'ros__parameters': {**ctl, 'setpoint_heartbeat': 0.0}},
        '/robbit/motor_driver': {'ros__parameters': {'command_heartbeat': 0.0}},
        'closed_loop': {'source': 'robbit_analysis.identify.closed_loop (lockstep, no DDS)'},
    }
    rows: dict[str, list] = {k: [] for k in ('enc', 'cmd', 'servo', 'event', 'state', 'pose')}
    pending: dict[int, tuple[int, int | None]] = {}  # sample index -> (current mA, pulse)
    steps = round(duration * NS / period_ns)
    model = motor.model
    for n in range(steps + 1):
        t_ns = hw.time_ns
        t = t_ns / NS
        counts, rpm, current, status = hw.feedback()
        velocity = model.flywheel_velocity(rpm)
        rows['enc'].append((t_ns, counts, rpm, current, status))
        if n % STATE_EVERY == 0:
            s = hw.state()
            rows['state'].append(
                (t_ns, s.x, s.y, s.phi, s.x_dot, s.y_dot, s.phi_dot, s.flywheel_angle,
                 s.flywheel_velocity, s.in_contact, s.normal_impulse, s.tangential_impulse,
                 s.brake_locked)
            )  # fmt: skip
            for frame in camera.add_state(t_ns, s.x, s.y, s.phi):
                if frame.stamp_ns < 0:  # jittered before the clock's start: no bag time
                    continue
                rows['pose'].append((frame.stamp_ns, t_ns, *frame.position, *frame.orientation))
        # brake_trigger on this sample, then motor_driver on its setpoint
        step = logic.on_sample(t, t, velocity)
        pulse = None
        if step.brake is not None:
            pulse = engage_us if step.brake else release_us
            rows['servo'].append((t_ns, pulse))
        out = step.out
        if out is not None and out.triggered[0]:
            rows['event'].append(
                (t_ns, int(out.hop[0]), velocity, float(out.impulse[0]),
                 float(logic.cycle.torque[0]), float(out.stance_time[0]))
            )  # fmt: skip
        command = motor.on_setpoint(t, step.torque)
        rows['cmd'].append((t_ns, int(command.current_ma), step.torque))
        pending[n] = (int(command.current_ma), pulse)
        # the sim's lockstep boundary: apply the answers to sample n - delay, then step
        due = pending.pop(n - lockstep_command_delay, None)
        if due is not None:
            hw.command_current(due[0])
            if due[1] is not None:
                hw.command_pulse(due[1])
        if n < steps:
            hw.advance()
    arrays = {k: np.array(v, dtype=float).reshape(len(v), -1) for k, v in rows.items()}
    arrays['enc_counts'] = np.array([r[1] for r in rows['enc']], np.int64)
    result = ClosedLoopRun(arrays, config, model)
    if path is not None:
        result.write(path)
    return result


class ClosedLoopRun:
    """A closed-loop run's records: `recording()` for the fit, `write(path)` for a bag."""

    def __init__(self, arrays: dict, config: dict, motor_model) -> None:
        self.arrays = arrays
        self.config = config
        self.motor_model = motor_model

    def recording(self, name: str = 'closed_loop', model: dict | None = None):
        """The identification's view of the run (recording.Recording), without a bag."""
        from robbit_sim.mocap_frames import poses_to_planar

        from .recording import Recording, sim_parameters

        a = self.arrays
        pose, enc, cmd = a['pose'], a['enc'], a['cmd']
        x, y, phi = poses_to_planar(pose[:, 2], pose[:, 4], *pose[:, 5:9].T)
        return Recording(
            name=name,
            source=name,
            sim=sim_parameters(model or {}),
            config=self.config,
            pose_t=pose[:, 0] * 1e-9,
            pose=np.vstack((x, y, np.unwrap(phi))),
            enc_t=enc[:, 0] * 1e-9,
            enc_counts=a['enc_counts'],
            current_t=enc[:, 0] * 1e-9,
            current_ma=enc[:, 3],
            command_t=cmd[:, 0] * 1e-9,
            command_ma=cmd[:, 1],
            setpoint_t=cmd[:, 0] * 1e-9,
            setpoint=cmd[:, 2],
            servo_t=a['servo'][:, 0] * 1e-9 if len(a['servo']) else np.zeros(0),
            servo_pulse=a['servo'][:, 1] if len(a['servo']) else np.zeros(0),
            brake_t=a['event'][:, 0] * 1e-9 if len(a['event']) else np.zeros(0),
        )

    @property
    def truth(self) -> dict:
        """sim_node's parameters of the run (flat names)."""
        from .recording import sim_parameters

        return sim_parameters(self.config)

    def write(self, path, exclude=()) -> pathlib.Path:
        """The run as a bag, laid out as a lockstep stack run records it; ``exclude``: topics
        (without the namespace, e.g. 'mocap/pose') left out, as a recording that lacks them."""
        from geometry_msgs.msg import PoseStamped

        from robbit_bag.writer import McapBagWriter, qos_dict
        from robbit_msgs.msg import (
            BrakeEvent,
            EncoderState,
            HwMotorCommand,
            HwMotorFeedback,
            HwServoCommand,
            MotorCommand,
            RobotState,
        )

        a = self.arrays
        path = pathlib.Path(path)
        writer = McapBagWriter(path, compression='zstd', overwrite=True)
        writer.add_metadata('robbit', {'parameters': json.dumps(self.config)})
        sensor = [qos_dict(reliability='best_effort')]
        reliable = [qos_dict(reliability='reliable')]
        events = [qos_dict(reliability='reliable', durability='transient_local')]
        enc, cmd = a['enc'], a['cmd']
        m = self.motor_model
        pose = a['pose']
        streams = [
            ('/robbit/mocap/pose', PoseStamped, sensor, pose[:, 0], pose[:, 1], {
                'header.frame_id': 'world', 'pose.position.x': pose[:, 2],
                'pose.position.y': pose[:, 3], 'pose.position.z': pose[:, 4],
                'pose.orientation.x': pose[:, 5], 'pose.orientation.y': pose[:, 6],
                'pose.orientation.z': pose[:, 7], 'pose.orientation.w': pose[:, 8]}),
            ('/robbit/encoder', EncoderState, sensor, enc[:, 0], enc[:, 0], {
                'counts': a['enc_counts'],
                'position': a['enc_counts'] * (2 * math.pi / m.counts_per_revolution)
                / m.gear_ratio,
                'velocity': enc[:, 2] * (2 * math.pi / 60.0) / m.gear_ratio}),
            ('/robbit/hw/motor/feedback', HwMotorFeedback, sensor, enc[:, 0], enc[:, 0], {
                'position_counts': a['enc_counts'], 'velocity_rpm': enc[:, 2],
                'current_ma': enc[:, 3], 'statusword': enc[:, 4]}),
            ('/robbit/hw/motor/command', HwMotorCommand, reliable, cmd[:, 0], cmd[:, 0], {
                'current_ma': cmd[:, 1]}),
            ('/robbit/motor/torque_setpoint', MotorCommand, reliable, cmd[:, 0], cmd[:, 0], {
                'torque': cmd[:, 2]}),
            ('/robbit/hw/servo/command', HwServoCommand, reliable, a['servo'][:, 0],
             a['servo'][:, 0], {'pulse_us': a['servo'][:, 1]}),
            ('/robbit/brake/events', BrakeEvent, events, a['event'][:, 0], a['event'][:, 0], {
                'hop': a['event'][:, 1], 'relative_speed': a['event'][:, 2],
                'impulse': a['event'][:, 3], 'torque': a['event'][:, 4],
                'stance_time': a['event'][:, 5]}),
            ('/robbit/sim/state', RobotState, sensor, a['state'][:, 0], a['state'][:, 0], {
                name: a['state'][:, i + 1] for i, name in enumerate((
                    'x', 'y', 'phi', 'x_dot', 'y_dot', 'phi_dot', 'flywheel_angle',
                    'flywheel_velocity', 'in_contact', 'normal_impulse', 'tangential_impulse',
                    'brake_locked'))}),
        ]  # fmt: skip
        records = []
        for topic, cls, qos, stamps, log, fields in streams:
            if topic.removeprefix('/robbit/') in exclude:
                continue
            kind = cls.__module__.split('.')[0] + '/msg/' + cls.__name__
            writer.add_topic(topic, kind, qos)
            for i, blob in enumerate(_encode(cls, kind, stamps, fields)):
                records.append((int(log[i]), topic, blob, int(stamps[i])))
        records.sort(key=lambda r: r[0])
        for log_ns, topic, blob, stamp_ns in records:
            writer.write(topic, blob, log_ns, stamp_ns)
        writer.close()
        return path


def _encode(cls, kind: str, stamps, fields: dict):
    """CDR of many messages of one fixed-layout type: a template serialized once, the fields
    written at their offsets (robbit_bag.reader.fixed_layout)."""
    from rclpy.serialization import serialize_message

    from robbit_bag.reader import fixed_layout
    from robbit_bag.writer import message_definition

    msg = cls()
    if 'header.frame_id' in fields:
        msg.header.frame_id = fields['header.frame_id']
    template = serialize_message(msg)
    layout = fixed_layout(kind, message_definition(kind), template)
    n = len(stamps)
    if layout is None:
        raise ValueError(f'{kind}: not a fixed layout')
    buf = np.tile(np.frombuffer(template, np.uint8), (n, 1))
    stamps = np.asarray(stamps, np.int64)
    columns = {'header.stamp.sec': stamps // NS, 'header.stamp.nanosec': stamps % NS}
    columns.update({k: v for k, v in fields.items() if k != 'header.frame_id'})
    for name, values in columns.items():
        offset, dtype = layout[name]
        view = np.asarray(values).astype(dtype)
        buf[:, offset : offset + dtype.itemsize] = view.view(np.uint8).reshape(n, dtype.itemsize)
    return [row.tobytes() for row in buf]


def draw(rng: np.random.Generator, spread: tuple[float, float] = (0.05, 0.2)) -> dict:
    """sim_node parameters moved away from the defaults the controller assumes: body
    inertia, eccentricity, friction, servo travel time and torque gain, each by 5-20 %."""
    lo, hi = spread

    def moved(value):
        return value * (1.0 + rng.choice((-1.0, 1.0)) * rng.uniform(lo, hi))

    from robbit_sim.devices import ServoModel

    servo = ServoModel()
    travel = moved(servo.travel_time)
    angle = abs(servo.engage_angle - servo.release_angle)
    return {
        'physics.body_inertia': moved(robot.BODY_INERTIA),
        'physics.eccentricity': moved(robot.ECCENTRICITY),
        'physics.friction': min(moved(1.0), 1.0) if rng.random() < 0.5 else moved(1.0),
        'servo.speed_deg_per_s': angle / travel,
        'epos2.torque_constant': moved(robot.TORQUE_CONSTANT),
    }


def travel_time(sim: dict) -> float:
    """The servo travel time [s] of sim_node parameters (defaults where absent)."""
    values = _sim_values(sim)
    angle = (
        abs(values['servo.engage_pulse_us'] - values['servo.release_pulse_us'])
        * values['servo.degrees_per_us']
    )
    return angle / values['servo.speed_deg_per_s']
