"""The robot's constants, the one source of every default that states them (ROS-free).

The sim's models (``robbit_sim.physics.RobotParams``, ``devices.Epos2Model`` / ``ServoModel``),
the drivers' declared parameter defaults (motor_driver, brake_trigger, the compensated
trigger), the analysis's cube comparison and the benches read these names; no YAML restates
them (docs/design.md, "Packages"). Values: paper Table I for the rigid body and the gear, the
motor and encoder of docs/hardware.md, the brake servo's calibrated pulse widths.
"""

from __future__ import annotations

# Paper Table I (SI).
RADIUS = 0.2  # disc radius R [m]
ECCENTRICITY = 0.1  # centre of the disc -> centre of mass a [m]
BODY_MASS = 0.974  # m_S [kg]
FLYWHEEL_MASS = 0.431  # m_R [kg]
BODY_INERTIA = 3e-3  # I_S about the CoM [kg*m^2]
FLYWHEEL_INERTIA = 1.5e-3  # I_R about its axis [kg*m^2]
GRAVITY = 9.81  # [m/s^2]
GEAR_RATIO = 2.4  # motor turns per flywheel turn

# Motor and encoder (docs/hardware.md).
TORQUE_CONSTANT = 0.0534  # EC 60 flat 100 W, k_T [N*m/A], motor side [U]
COUNTS_PER_REVOLUTION = 2000  # quadrature counts per motor revolution: 500-line encoder x 4 [U]

# Brake servo (Parallax standard servo, docs/hardware.md).
SERVO_RELEASE_PULSE_US = 1500  # pulse width with the brake released [us]
SERVO_ENGAGE_PULSE_US = 1600  # pulse width with the brake engaged [us]
SERVO_FRAME_PERIOD = 0.02  # a new pulse width takes effect at the next frame [s]
