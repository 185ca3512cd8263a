"""Install robbit_control: executables go to lib/robbit_control/ where `ros2 run` finds them."""

import os
import sys

sys.path.insert(
    0, os.path.join(os.path.dirname(os.path.realpath(__file__)), '..', 'robbit_common')
)
from robbit_setup import robbit_setup

# Executable -> entry point: lib/robbit_control/<name>; build_ws.sh links robbit-<name>.
EXECUTABLES = {
    'motor_driver': 'robbit_control.motor_driver:main',
    'brake_trigger': 'robbit_control.brake_trigger:main',
}

robbit_setup(
    'robbit_control',
    'Robbit drivers: motor-torque driver and servo-brake trigger (MSI cycle).',
    EXECUTABLES,
)
