"""Physical parameters of Robbit (paper Table I) and the modelling choices the paper leaves open.

The Table I values are ``robbit_common.robot``'s (the one source the drivers' defaults read too).

All values are SI: metres, kilograms, kg·m², seconds, m/s², N·m on the flywheel side of the gear.
The dataclass is frozen and validated on construction, so a `RobotParams` that exists is usable.
"""

from __future__ import annotations

from collections.abc import Mapping
import dataclasses
from dataclasses import dataclass
import math
from typing import Any

from robbit_common import robot

from .shape import parse_shape

MASS_MODELS = ('total', 'body')
BRAKE_MODELS = ('ideal', 'servo')

# Brake plate travel time. No stored Parallax document gives the servo speed; the one modelling
# file found uses 60°/0.19 s (hardware.md, tag [U]). The plate swings about 18° between release
# (1500 µs) and engage (1600 µs) pulses (devices.ServoModel defaults), so 18° · 0.19 s / 60°.
DEFAULT_SERVO_TRAVEL_TIME = 18.0 * 0.19 / 60.0


@dataclass(frozen=True)
class RobotParams:
    """Robbit's rigid-body parameters and modelling switches.

    Geometry: `shape` 'disc' (radius `radius` R [m]) or 'ellipse:A:B' (semi-axes A along the
    body x axis, horizontal at rest, and B along the body y axis [m]; `radius` is then unused),
    `eccentricity` a [m] from the centre to the centre of mass (CoM), below it at rest.
    Inertia: `body_mass` m_S, `flywheel_mass` m_R [kg], `body_inertia` I_S and
    `flywheel_inertia` I_R [kg·m²] about the CoM (the flywheel axis is at the CoM).
    `gravity` g [m/s²], `friction` μ (Coulomb, dimensionless), `gear_ratio` (motor turns per
    flywheel turn; physics itself works on the flywheel side, the ratio is kept here for the
    device models), `dt` [s] the physics step.

    `mass_model`: 'total' (default) uses m = m_S + m_R for translation, 'body' uses m_S alone.
    `brake_model`: 'ideal' (default) locks the flywheel instantaneously on a rising edge of the
    brake command; 'servo' closes a plate after `servo_travel_time` [s] and locks when the next
    of `brake_pins` pins reaches it (see docs/model.md).
    """

    radius: float = robot.RADIUS
    eccentricity: float = robot.ECCENTRICITY
    body_mass: float = robot.BODY_MASS
    flywheel_mass: float = robot.FLYWHEEL_MASS
    body_inertia: float = robot.BODY_INERTIA
    flywheel_inertia: float = robot.FLYWHEEL_INERTIA
    gravity: float = robot.GRAVITY
    friction: float = 1.0
    gear_ratio: float = robot.GEAR_RATIO
    dt: float = 2e-4
    mass_model: str = 'total'
    brake_model: str = 'ideal'
    servo_travel_time: float = DEFAULT_SERVO_TRAVEL_TIME
    brake_pins: int = 3
    shape: str = 'disc'

    def __post_init__(self) -> None:
        problems = []
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if f.type == 'float':
                if isinstance(value, bool) or not isinstance(value, int | float):
                    problems.append(f'{f.name} must be a number, got {value!r}')
                elif not math.isfinite(value):
                    problems.append(f'{f.name} must be finite, got {value!r}')
                else:
                    object.__setattr__(self, f.name, float(value))
        if problems:
            raise ValueError('invalid RobotParams: ' + '; '.join(problems))

        try:
            self.foot()
        except ValueError as exc:
            problems.append(str(exc))
        for name in ('body_mass', 'flywheel_mass', 'body_inertia', 'flywheel_inertia'):
            if not getattr(self, name) > 0.0:
                problems.append(f'{name} must be > 0, got {getattr(self, name)}')
        if self.gravity < 0.0:
            problems.append(f'gravity must be >= 0, got {self.gravity}')
        if self.friction < 0.0:
            problems.append(f'friction must be >= 0, got {self.friction}')
        if not self.gear_ratio > 0.0:
            problems.append(f'gear_ratio must be > 0, got {self.gear_ratio}')
        if not 0.0 < self.dt <= 1e-2:
            problems.append(f'dt must be in (0, 1e-2] s, got {self.dt}')
        if self.mass_model not in MASS_MODELS:
            problems.append(f'mass_model must be one of {MASS_MODELS}, got {self.mass_model!r}')
        if self.brake_model not in BRAKE_MODELS:
            problems.append(f'brake_model must be one of {BRAKE_MODELS}, got {self.brake_model!r}')
        if self.servo_travel_time < 0.0:
            problems.append(f'servo_travel_time must be >= 0 s, got {self.servo_travel_time}')
        pins = self.brake_pins
        if isinstance(pins, bool) or not isinstance(pins, int) or pins < 1:
            problems.append(f'brake_pins must be an integer >= 1, got {pins!r}')
        if problems:
            raise ValueError('invalid RobotParams: ' + '; '.join(problems))

    # -- derived quantities -------------------------------------------------------------------

    @property
    def mass(self) -> float:
        """Translational mass m [kg] per `mass_model`."""
        if self.mass_model == 'total':
            return self.body_mass + self.flywheel_mass
        return self.body_mass

    @property
    def impulse_gain(self) -> float:
        """I_S·I_R/(I_S+I_R) [kg·m²]: dζ = impulse_gain · ω_rel (paper eqs 8-9)."""
        I_S, I_R = self.body_inertia, self.flywheel_inertia
        return I_S * I_R / (I_S + I_R)

    @property
    def rest_height(self) -> float:
        """CoM height at the rest posture φ = 0 [m]: R − a (disc), B − a (ellipse)."""
        return self.foot().rest_height()

    def foot(self):
        """The foot shape (shape.OffCentredDisc or shape.Ellipse); ValueError if invalid."""
        return parse_shape(self.shape, self.radius, self.eccentricity)

    # -- construction from ROS parameters / YAML ----------------------------------------------

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(cls))

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> RobotParams:
        """Build from a mapping with the field names; missing keys keep their defaults.

        Unknown keys raise ValueError naming them (a typo must not silently fall back to a
        default).
        """
        known = set(cls.field_names())
        unknown = sorted(k for k in values if k not in known)
        if unknown:
            raise ValueError(
                f'unknown RobotParams key(s): {", ".join(unknown)}; '
                f'known: {", ".join(sorted(known))}'
            )
        return cls(**dict(values))

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def replace(self, **changes: Any) -> RobotParams:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)
