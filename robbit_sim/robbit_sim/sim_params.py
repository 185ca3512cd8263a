"""Parameter tables of `sim_node` and `mocap_node`: name, default, unit, range, description.

ROS-free tables of `robbit_common.param_spec.ParamSpec` (so tests and docs can read them
without a node); the nodes declare them with `robbit_common.params.declare_all`
(ParameterDescriptor description with the unit, FloatingPointRange/IntegerRange bounds and
read_only). The YAML files in
robbit_sim/config/ list the same parameters with the same defaults (a test checks it).

Physics defaults come from `RobotParams` (paper Table I), device defaults from the
`Epos2Model` / `ServoModel` constructors, so there is one source for every number.
"""

from __future__ import annotations

import inspect

from robbit_common.param_spec import ParamSpec, defaults  # noqa: F401  (re-exported)

from .devices import Epos2Model, ServoModel
from .physics import BRAKE_MODELS, MASS_MODELS, RobotParams

PACING_MODES = ('realtime', 'max', 'lockstep')
MOCAP_BACKENDS = ('sim', 'csv')


def _ctor_default(cls, name):
    return inspect.signature(cls).parameters[name].default


_RP = RobotParams()
_SERVO_DEFAULT_TRAVEL = ServoModel().travel_time

PHYSICS_SPECS = (
    ParamSpec(
        'physics.shape',
        _RP.shape,
        '',
        "foot: 'disc' (radius R) or 'ellipse:A:B' (semi-axes A along the body x axis, "
        'horizontal at rest, and B along the body y axis in m; radius then unused)',
        read_only=True,
    ),
    ParamSpec('physics.radius', _RP.radius, 'm', 'disc radius R', 1e-3, 10.0, True),
    ParamSpec(
        'physics.eccentricity',
        _RP.eccentricity,
        'm',
        'distance a from the centre of the disc (ellipse) to the centre of mass, below it at '
        'rest (must be < radius, < B)',
        1e-4,
        10.0,
        True,
    ),
    ParamSpec('physics.body_mass', _RP.body_mass, 'kg', 'body mass m_S', 1e-3, 100.0, True),
    ParamSpec(
        'physics.flywheel_mass', _RP.flywheel_mass, 'kg', 'flywheel mass m_R', 1e-3, 100.0, True
    ),
    ParamSpec(
        'physics.body_inertia',
        _RP.body_inertia,
        'kg*m^2',
        'body moment of inertia I_S about the CoM',
        1e-7,
        10.0,
        True,
    ),
    ParamSpec(
        'physics.flywheel_inertia',
        _RP.flywheel_inertia,
        'kg*m^2',
        'flywheel moment of inertia I_R about its axis (at the CoM)',
        1e-7,
        10.0,
        True,
    ),
    ParamSpec(
        'physics.gravity', _RP.gravity, 'm/s^2', 'gravitational acceleration', 0.0, 100.0, True
    ),
    ParamSpec(
        'physics.friction', _RP.friction, '1', 'Coulomb friction coefficient mu', 0.0, 10.0, True
    ),
    ParamSpec(
        'physics.gear_ratio',
        _RP.gear_ratio,
        '1',
        'motor turns per flywheel turn (EPOS2 model and encoder use it too)',
        0.01,
        1000.0,
        True,
    ),
    ParamSpec(
        'physics.dt',
        _RP.dt,
        's',
        'physics step; control_period must be a whole number of steps',
        1e-6,
        1e-2,
        True,
    ),
    ParamSpec(
        'physics.mass_model',
        _RP.mass_model,
        '',
        "translational mass: 'total' m_S + m_R, 'body' m_S only",
        read_only=True,
        choices=MASS_MODELS,
    ),
    ParamSpec(
        'physics.brake_model',
        _RP.brake_model,
        '',
        "brake: 'ideal' locks once when the servo plate reaches the engage angle; 'servo' "
        'lets the physics close the plate (servo_travel_time) and lock on the next pin',
        read_only=True,
        choices=BRAKE_MODELS,
    ),
    ParamSpec(
        'physics.servo_travel_time',
        _SERVO_DEFAULT_TRAVEL,
        's',
        "plate travel time of brake_model 'servo' (default: the servo model's travel time)",
        0.0,
        1.0,
        True,
    ),
    ParamSpec(
        'physics.brake_pins',
        _RP.brake_pins,
        '1',
        "pins on the flywheel that the plate can catch (brake_model 'servo')",
        1,
        36,
        True,
    ),
)

_E = Epos2Model
_S = ServoModel
DEVICE_SPECS = (
    ParamSpec(
        'epos2.torque_constant',
        _ctor_default(_E, 'torque_constant'),
        'N*m/A',
        'motor torque constant, motor side (EC 60 flat 100 W) [U]',
        1e-4,
        10.0,
        True,
    ),
    ParamSpec(
        'epos2.current_limit_ma',
        _ctor_default(_E, 'current_limit_ma'),
        'mA',
        'EPOS2 current limit: hw/motor/command is clamped to +-this',
        0.0,
        50000.0,
        True,
    ),
    ParamSpec(
        'epos2.current_time_constant',
        _ctor_default(_E, 'current_time_constant'),
        's',
        'first-order lag of the current loop (0: instantaneous) [U]',
        0.0,
        0.1,
        True,
    ),
    ParamSpec(
        'epos2.current_slew_rate',
        0.0,
        'mA/s',
        'current slew-rate limit on top of the lag (0: none)',
        0.0,
        1e9,
        True,
    ),
    ParamSpec(
        'epos2.max_speed_rpm',
        float(_ctor_default(_E, 'max_speed_rpm')),
        'rpm',
        'motor speed above which the EPOS2 stops driving further (0: no limit) [U]',
        0.0,
        1e5,
        True,
    ),
    ParamSpec(
        'epos2.counts_per_revolution',
        _ctor_default(_E, 'counts_per_revolution'),
        'counts',
        'quadrature counts per motor revolution [U]',
        1,
        1 << 20,
        True,
    ),
    ParamSpec(
        'epos2.velocity_window',
        _ctor_default(_E, 'velocity_window'),
        's',
        'velocity = count difference over this window (>= control_period)',
        1e-4,
        1.0,
        True,
    ),
    ParamSpec(
        'epos2.current_noise_ma',
        _ctor_default(_E, 'current_noise_ma'),
        'mA',
        'Gaussian noise on the reported current',
        0.0,
        1000.0,
        True,
    ),
    ParamSpec(
        'epos2.seed',
        0,
        '',
        'seed of the current-noise generator (reproducible runs)',
        0,
        2**31 - 1,
        True,
    ),
    ParamSpec(
        'servo.release_pulse_us',
        _ctor_default(_S, 'release_pulse_us'),
        'us',
        'pulse width at which the plate is open (must match the brake link)',
        500.0,
        2500.0,
        True,
    ),
    ParamSpec(
        'servo.engage_pulse_us',
        _ctor_default(_S, 'engage_pulse_us'),
        'us',
        'pulse width at which the plate is closed (must match the brake link)',
        500.0,
        2500.0,
        True,
    ),
    ParamSpec(
        'servo.pulse_min_us',
        _ctor_default(_S, 'pulse_min_us'),
        'us',
        'shortest valid pulse; shorter hw/servo/command pulses are ignored with a warning',
        500.0,
        2500.0,
        True,
    ),
    ParamSpec(
        'servo.pulse_max_us',
        _ctor_default(_S, 'pulse_max_us'),
        'us',
        'longest valid pulse; longer hw/servo/command pulses are ignored with a warning',
        500.0,
        2500.0,
        True,
    ),
    ParamSpec(
        'servo.degrees_per_us',
        _ctor_default(_S, 'degrees_per_us'),
        'deg/us',
        'horn angle per microsecond of pulse width',
        1e-3,
        10.0,
        True,
    ),
    ParamSpec(
        'servo.speed_deg_per_s',
        _ctor_default(_S, 'speed_deg_per_s'),
        'deg/s',
        'horn speed (60 deg per 0.19 s unloaded) [U]',
        1.0,
        1e4,
        True,
    ),
    ParamSpec(
        'servo.frame_period',
        _ctor_default(_S, 'frame_period'),
        's',
        'servo frame: a new pulse width takes effect at the next frame (0: at once)',
        0.0,
        0.1,
        True,
    ),
)

NODE_SPECS = (
    ParamSpec(
        'pacing',
        'realtime',
        '',
        'realtime: sim time follows the wall clock times realtime_factor; max: no sleeping; '
        'lockstep: each control period waits for the hw/motor/command stamped with the '
        'feedback stamp it answers (lockstep_command_delay periods back); read-only: the '
        "drivers' heartbeats and watchdogs and the control path's priority are set up for it",
        read_only=True,
        choices=PACING_MODES,
    ),
    ParamSpec(
        'realtime_factor', 1.0, '1', 'sim seconds per wall second in realtime pacing', 0.01, 100.0
    ),
    ParamSpec(
        'realtime_catchup',
        1.25,
        '1',
        'realtime: after a stall of the node, sim time runs at most this many times the '
        'factor until it is back on the clock (a burst of samples would trip the '
        "controllers' sim-time watchdogs)",
        1.0,
        4.0,
    ),
    ParamSpec(
        'realtime_max_lag',
        0.1,
        's',
        'realtime: further behind its clock than this, the sim gives the time up (a counted '
        'slip) instead of catching it up',
        0.0,
        10.0,
    ),
    ParamSpec(
        'lockstep_timeout',
        1.0,
        's',
        'wall time lockstep waits for the command of a period before it logs and proceeds',
        1e-3,
        600.0,
    ),
    ParamSpec(
        'lockstep_command_delay',
        4,
        'periods',
        'lockstep: the hw/motor/command answering the feedback of period k takes effect at the '
        'boundary k + this (servo commands: at least one period); up to this many samples are '
        'in flight, so the handshake is not one DDS round trip per period; 0: at once; '
        'read-only (the handshake and two runs being identical rest on it)',
        0,
        100,
        True,
    ),
    ParamSpec(
        'lockstep_resend_period',
        0.05,
        's',
        "wall time after which lockstep publishes the period's feedback again, until the first "
        'command has arrived (best-effort loss while endpoints match)',
        1e-3,
        10.0,
    ),
    ParamSpec(
        'autostart',
        True,
        '',
        'start stepping at once; false: hold at t = 0 until ~/start is called',
        read_only=True,
    ),
    ParamSpec(
        'wait_for_clock_subscribers',
        0,
        '',
        'hold t = 0 until /clock has this many subscribers (every use_sim_time node): a node '
        'whose clock starts late sees its clock jump, which trips sim-time watchdogs',
        0,
        1000,
        True,
    ),
    ParamSpec(
        'control_period',
        1e-3,
        's',
        'control period = EPOS2 sample period: hw/motor/feedback is published once per period',
        1e-4,
        1e-2,
        True,
    ),
    ParamSpec(
        'clock_publish_rate',
        1000.0,
        'Hz',
        'rate of /clock in sim time (a divisor of the control rate)',
        1.0,
        10000.0,
        True,
    ),
    ParamSpec(
        'state_publish_rate',
        1000.0,
        'Hz',
        'rate of sim/state in sim time (a divisor of the control rate); impulses are summed '
        'over the interval',
        1.0,
        10000.0,
        True,
    ),
    ParamSpec(
        'rtf_log_period',
        5.0,
        's',
        'wall time between log lines with the achieved real-time factor (0: only at shutdown)',
        0.0,
        3600.0,
    ),
)

SIM_SPECS = NODE_SPECS + PHYSICS_SPECS + DEVICE_SPECS

MOCAP_SPECS = (
    ParamSpec('backend', 'sim', '', 'pose source', read_only=True, choices=MOCAP_BACKENDS),
    ParamSpec('frame_id', 'world', '', 'header.frame_id of mocap/pose (x forward, y left, z up)'),
    ParamSpec('rate', 250.0, 'Hz', 'camera frame rate (backend sim)', 1.0, 2000.0, True),
    ParamSpec(
        'latency',
        0.006,
        's',
        'exposure to publication (camera 4 ms + solve and network); poses are stamped at '
        'exposure time (backend sim)',
        0.0,
        1.0,
        True,
    ),
    ParamSpec(
        'stamp',
        'exposure',
        '',
        "what a pose's stamp is (backend sim): 'exposure' (the camera's exposure time, as "
        "Motive reports it) or 'publication' (when it is published, latency later, as a driver "
        'that stamps on receipt does: the pose then lags its stamp)',
        read_only=True,
        choices=('exposure', 'publication'),
    ),
    ParamSpec(
        'poll_period',
        0.004,
        's',
        'wall time between takes of the queued sim/state messages (backend sim): batches cost '
        'a fraction of one callback per 1 kHz state; publication lags by up to this much, the '
        'stamps (exposure times) do not move; 0: one callback per state',
        0.0,
        0.1,
        True,
    ),
    ParamSpec(
        'frame_jitter',
        0.0001,
        's',
        'uniform +- jitter of the exposure instants (backend sim)',
        0.0,
        0.01,
        True,
    ),
    ParamSpec(
        'position_noise_std',
        0.0002,
        'm',
        'white Gaussian position noise per axis (backend sim)',
        0.0,
        0.1,
        True,
    ),
    ParamSpec(
        'angle_noise_std',
        0.00175,
        'rad',
        'small-angle Gaussian orientation noise per axis (backend sim)',
        0.0,
        0.5,
        True,
    ),
    ParamSpec(
        'dropout_probability',
        0.002,
        '1/frame',
        'probability per frame that an occlusion burst starts (Gilbert-Elliott good -> bad)',
        0.0,
        1.0,
        True,
    ),
    ParamSpec(
        'dropout_mean_length',
        20.0,
        'frames',
        'mean length of an occlusion burst (geometric)',
        1.0,
        10000.0,
        True,
    ),
    ParamSpec(
        'single_frame_loss',
        0.001,
        '1/frame',
        'probability of an isolated lost frame',
        0.0,
        1.0,
        True,
    ),
    ParamSpec('seed', 0, '', 'seed of the noise and dropout generator', 0, 2**31 - 1, True),
    ParamSpec('csv_path', '', '', 'Motive CSV export to replay (backend csv)', read_only=True),
    ParamSpec(
        'rigid_body',
        '',
        '',
        'rigid body to replay from the export (empty: the first one)',
        read_only=True,
    ),
    ParamSpec(
        'up_axis',
        'y_up',
        '',
        "up axis of the export: 'y_up' (Motive default, converted to Z-up) or 'z_up' (plain "
        "'y'/'z' would read as booleans in YAML)",
        read_only=True,
        choices=('y_up', 'z_up'),
    ),
    ParamSpec(
        'length_units',
        '',
        '',
        "override of the export's Length Units ('m', 'cm', 'mm'; empty: from the header)",
        read_only=True,
        choices=('', 'm', 'cm', 'mm'),
    ),
    ParamSpec(
        'replay_rate',
        1.0,
        '1',
        'replay speed: export seconds per node-clock second (backend csv)',
        0.01,
        100.0,
        True,
    ),
    ParamSpec(
        'loop', False, '', 'start the export again at its end (backend csv)', read_only=True
    ),
)


def robot_params_from(values: dict) -> RobotParams:
    """RobotParams from {'physics.<field>': value}; ValueError with the reason if invalid."""
    prefix = 'physics.'
    return RobotParams.from_dict(
        {k[len(prefix) :]: v for k, v in values.items() if k.startswith(prefix)}
    )


def epos2_from(values: dict, gear_ratio: float, sample_period: float) -> Epos2Model:
    """Epos2Model from {'epos2.<name>': value}; 0 means 'none' for slew rate and speed."""
    v = {k.split('.', 1)[1]: val for k, val in values.items() if k.startswith('epos2.')}
    return Epos2Model(
        torque_constant=v['torque_constant'],
        gear_ratio=gear_ratio,
        current_limit_ma=v['current_limit_ma'],
        current_time_constant=v['current_time_constant'],
        current_slew_rate=v['current_slew_rate'] or None,
        max_speed_rpm=v['max_speed_rpm'] or None,
        counts_per_revolution=v['counts_per_revolution'],
        velocity_window=v['velocity_window'],
        sample_period=sample_period,
        current_noise_ma=v['current_noise_ma'],
        seed=v['seed'],
    )


def servo_from(values: dict) -> ServoModel:
    v = {k.split('.', 1)[1]: val for k, val in values.items() if k.startswith('servo.')}
    return ServoModel(**v)


def check_sim_values(values: dict) -> str:
    """'' if the sim_node parameter set is consistent, else the reason (R <= a, ...)."""
    try:
        params = robot_params_from(values)
        period = values['control_period']
        steps = period / params.dt
        if abs(steps - round(steps)) > 1e-6 or round(steps) < 1:
            return f'control_period {period} s is not a whole number of physics.dt {params.dt} s'
        rate = 1.0 / period
        for name in ('clock_publish_rate', 'state_publish_rate'):
            ratio = rate / values[name]
            if values[name] > rate * (1 + 1e-9) or abs(ratio - round(ratio)) > 1e-6:
                return f'{name} {values[name]} Hz must divide the control rate {rate:g} Hz'
        epos2_from(values, params.gear_ratio, period)
        servo_from(values)
        if values['pacing'] not in PACING_MODES:
            return f'pacing must be one of {PACING_MODES}, got {values["pacing"]!r}'
    except (ValueError, TypeError, KeyError) as error:
        return str(error)
    return ''
