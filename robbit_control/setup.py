"""Install robbit_control: executables (setup.cfg) go to lib/robbit_control/ for `ros2 run`."""

import os
import sys

sys.path.insert(
    0, os.path.join(os.path.dirname(os.path.realpath(__file__)), '..', 'robbit_common')
)
from robbit_setup import robbit_setup

robbit_setup(
    'robbit_control',
    'Robbit drivers: motor-torque driver and servo-brake trigger (MSI cycle).',
)
