"""Install robbit_common (a library: no executables)."""

import os
import sys

sys.path.insert(0, os.path.dirname(os.path.realpath(__file__)))
from robbit_setup import robbit_setup

robbit_setup(
    'robbit_common',
    'Robbit shared node plumbing and the graph contract: topics, QoS, parameters, main().',
)
