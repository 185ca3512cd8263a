"""Install robbit_sim: executables go to lib/robbit_sim/ where `ros2 run` finds them."""

import os
import sys

sys.path.insert(
    0, os.path.join(os.path.dirname(os.path.realpath(__file__)), '..', 'robbit_common')
)
from robbit_setup import robbit_setup

# Executable -> entry point: lib/robbit_sim/<name>; build_ws.sh links robbit-<name>.
EXECUTABLES = {
    'sim_node': 'robbit_sim.sim_node:main',
    'mocap_node': 'robbit_sim.mocap_node:main',
    'epos2_emulator': 'robbit_sim.emulator_nodes:epos2_main',
    'servo_emulator': 'robbit_sim.emulator_nodes:servo_main',
}

robbit_setup(
    'robbit_sim',
    'Robbit physics simulation, sim node, mocap source and device emulators.',
    EXECUTABLES,
)
