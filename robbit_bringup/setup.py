"""Install robbit_bringup: executables go to lib/robbit_bringup/ where `ros2 run` finds them."""

import os
import sys

sys.path.insert(
    0, os.path.join(os.path.dirname(os.path.realpath(__file__)), '..', 'robbit_common')
)
from robbit_setup import robbit_setup

# Executable -> entry point: lib/robbit_bringup/<name>; build_ws.sh links robbit-<name>.
EXECUTABLES = {
    'recorder': 'robbit_bringup.recorder:main',
    'stack': 'robbit_bringup.stack:main',
    'demo': 'robbit_bringup.demo:main',
}

robbit_setup(
    'robbit_bringup',
    'Robbit bringup: one YAML, the stack launcher, launch file, MCAP recorder.',
    EXECUTABLES,
)
