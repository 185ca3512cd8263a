"""What a recorded run gives the identification: the robot's own measurements, as arrays.

ROS-free. A bag (or a bag plus a Motive CSV) becomes a :class:`Recording` from the topics a real
robot records, never ``sim/state`` (ground truth: the benches and tests read it to check, the
fit never does):

- ``mocap/pose``: planar pose (x, y, φ) at each pose stamp (noisy, delayed, with dropouts), or
  the rigid body of ``--mocap-csv`` (its own clock, aligned to the bag's by :mod:`.align`);
- ``encoder``: flywheel angle relative to the body from the raw counts, at each sample stamp;
- ``hw/motor/feedback`` (the EPOS2 sample: counts and motor current) when the bag has it, the
  motor current the torque comes from; else ``motor/torque_setpoint`` (the torque asked for);
- ``hw/motor/command``: the current setpoints sent (for snapping the reconstructed ones);
- ``hw/servo/command``: brake pulse widths (their stamps start each brake delay).

The model the fit starts from is *not* the bag's: a sim run's bag records the sim's own
parameters, the ground truth of the run. The starting values and the model's structure (physics
step, encoder resolution, servo widths, ...) come from sim_node's declared defaults, or from a
parameter file the user gives (``--config``: their best knowledge of the robot). From the bag's
``robbit`` record (the run's effective parameters) only the run's timing is read: the pacing and
the link delays of the commands.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
import pathlib

import numpy as np

from robbit_bag.bag import read_columns
from robbit_bag.reader import BagError
from robbit_sim.mocap_frames import poses_to_planar

POSE_FIELDS = (
    'pose.position.x',
    'pose.position.z',
    'pose.orientation.x',
    'pose.orientation.y',
    'pose.orientation.z',
    'pose.orientation.w',
)
WANTED = {
    'mocap/pose': POSE_FIELDS,
    'encoder': ('counts',),
    'hw/motor/feedback': ('position_counts', 'current_ma'),
    'hw/motor/command': ('current_ma',),
    'hw/servo/command': ('pulse_us',),
    'motor/torque_setpoint': ('torque',),
    'brake/events': ('impulse',),
}
NS = 1_000_000_000


class RecordingError(ValueError):
    """The recording cannot be identified from; the message names what is missing."""


@dataclass
class Recording:
    """One run's measurements. Times [s] on the bag's clock (header stamps)."""

    name: str
    source: str  # the bag's path (and the CSV's, if its poses replaced the bag's)
    sim: dict  # the model's sim_node parameters (the fit's start): 'physics.body_inertia', ...
    config: dict  # the run's recorded parameter file (every node), {} if the bag has none
    pose_t: np.ndarray
    pose: np.ndarray  # (3, n): x, y [m], φ [rad] (unwrapped)
    enc_t: np.ndarray
    enc_counts: np.ndarray  # motor-side counts (int64)
    current_t: np.ndarray | None  # hw/motor/feedback stamps, or None
    current_ma: np.ndarray | None  # motor current at those samples [mA]
    command_t: np.ndarray | None  # hw/motor/command stamps
    command_ma: np.ndarray | None
    setpoint_t: np.ndarray | None  # motor/torque_setpoint (flywheel side, N*m)
    setpoint: np.ndarray | None
    servo_t: np.ndarray  # hw/servo/command stamps
    servo_pulse: np.ndarray  # [us]
    brake_t: np.ndarray  # brake/events stamps
    pose_source: str = 'mocap/pose'
    mocap_offset: float = 0.0  # CSV time + offset = bag time [s] (0 for the bag's own poses)
    notes: list = field(default_factory=list)

    # -- derived --------------------------------------------------------------------------
    @property
    def counts_per_radian(self) -> float:
        """Motor counts per radian of flywheel angle (cpr · gear / 2π)."""
        return (
            self.sim['epos2.counts_per_revolution']
            * self.sim['physics.gear_ratio']
            / (2.0 * math.pi)
        )

    @property
    def theta(self) -> np.ndarray:
        """Flywheel angle relative to the body [rad] at each encoder sample: the middle of its
        count (an incremental encoder floors)."""
        return (self.enc_counts + 0.5) / self.counts_per_radian

    @property
    def engage_pulse(self) -> float:
        return float(self.sim['servo.engage_pulse_us'])

    @property
    def release_pulse(self) -> float:
        return float(self.sim['servo.release_pulse_us'])

    def engage_times(self) -> np.ndarray:
        """Stamps of the servo commands that start a brake (release -> engage)."""
        mid = 0.5 * (self.engage_pulse + self.release_pulse)
        engaged = (self.servo_pulse > mid) == (self.engage_pulse > mid)
        rising = engaged & ~np.concatenate(([False], engaged[:-1]))
        return self.servo_t[rising]

    @property
    def recorded_sim(self) -> dict:
        """sim_node's parameters as the bag recorded them (a sim run's truth: for checks and
        for the run's timing, never for the fit's start)."""
        return sim_parameters(self.config)

    @property
    def duration(self) -> float:
        return float(self.enc_t[-1] - self.enc_t[0]) if len(self.enc_t) > 1 else 0.0


# -- configuration --------------------------------------------------------------------------


def _flatten(prefix: str, value, out: dict) -> None:
    if isinstance(value, dict):
        for key, sub in value.items():
            _flatten(f'{prefix}.{key}' if prefix else str(key), sub, out)
    else:
        out[prefix] = value


def node_parameters(config: dict, node: str) -> dict:
    """{name: value} of ``node``'s section in a parameter file (nested names dotted)."""
    for key, section in (config or {}).items():
        if str(key).rstrip('/').split('/')[-1] == node and isinstance(section, dict):
            values: dict = {}
            _flatten('', section.get('ros__parameters', {}) or {}, values)
            return values
    return {}


def sim_parameters(config: dict) -> dict:
    """sim_node's parameters: the file's values over the node's declared defaults."""
    from robbit_sim.sim_params import SIM_SPECS, defaults

    values = defaults(SIM_SPECS)
    for name, value in node_parameters(config, 'sim_node').items():
        if name in values:
            values[name] = value
    return values


# -- reading --------------------------------------------------------------------------------


def _times(topic) -> np.ndarray:
    return topic.stamp_ns.astype(np.float64) * 1e-9


def read_recording(path, *, model: dict | None = None) -> Recording:
    """The measurements of one bag; RecordingError naming what is missing. ``model``: a parsed
    parameter file whose sim_node section is the model to start from (None: the defaults)."""
    path = pathlib.Path(path)
    if not path.exists():
        raise RecordingError(f'{path}: no such bag')
    try:
        run = read_columns(path, WANTED)
    except (BagError, OSError) as error:
        raise RecordingError(f'{path}: {error}') from None
    config = run.parameters
    sim = sim_parameters(model or {})
    enc = run.topic('encoder')
    if enc is None or len(enc) < 100:
        raise RecordingError(
            f'{path}: no encoder stream ({0 if enc is None else len(enc)} samples on '
            "'encoder'); the fit needs the flywheel angle the motor driver publishes"
        )
    pose = run.topic('mocap/pose')
    if pose is not None and len(pose) >= 2:
        x, y, phi = poses_to_planar(*(pose.field(f) for f in POSE_FIELDS))
        pose_t, planar = _times(pose), np.vstack((x, y, np.unwrap(phi)))
    else:
        pose_t, planar = np.zeros(0), np.zeros((3, 0))
    fb = run.topic('hw/motor/feedback')
    cmd = run.topic('hw/motor/command')
    sp = run.topic('motor/torque_setpoint')
    servo = run.topic('hw/servo/command')
    brakes = run.topic('brake/events')
    return Recording(
        name=path.stem,
        source=str(path),
        sim=sim,
        config=config or {},
        pose_t=pose_t,
        pose=planar,
        enc_t=_times(enc),
        enc_counts=enc.field('counts').astype(np.int64),
        current_t=_times(fb) if fb is not None and len(fb) else None,
        current_ma=fb.field('current_ma') if fb is not None and len(fb) else None,
        command_t=_times(cmd) if cmd is not None and len(cmd) else None,
        command_ma=cmd.field('current_ma') if cmd is not None and len(cmd) else None,
        setpoint_t=_times(sp) if sp is not None and len(sp) else None,
        setpoint=sp.field('torque') if sp is not None and len(sp) else None,
        servo_t=_times(servo) if servo is not None else np.zeros(0),
        servo_pulse=servo.field('pulse_us') if servo is not None else np.zeros(0),
        brake_t=_times(brakes) if brakes is not None else np.zeros(0),
    )
