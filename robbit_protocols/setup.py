"""Install robbit_protocols (a library: no executables)."""

import os
import sys

sys.path.insert(
    0, os.path.join(os.path.dirname(os.path.realpath(__file__)), '..', 'robbit_common')
)
from robbit_setup import robbit_setup

robbit_setup(
    'robbit_protocols',
    'Robbit wire protocols (ROS-free): EPOS2 framing, CRC, objects; the servo line grammar.',
)
