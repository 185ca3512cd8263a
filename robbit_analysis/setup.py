"""Install robbit_analysis: executables go to lib/robbit_analysis/ where `ros2 run` finds them."""

import os
import sys

sys.path.insert(
    0, os.path.join(os.path.dirname(os.path.realpath(__file__)), '..', 'robbit_common')
)
from robbit_setup import robbit_setup

# Executable -> entry point: lib/robbit_analysis/<name>; build_ws.sh links robbit-<name>.
EXECUTABLES = {
    'fixed_points': 'robbit_analysis.fixed_points_cli:main',
    'sweep': 'robbit_analysis.sweep:main',
    'analyze': 'robbit_analysis.analyze:main',
    'replay': 'robbit_analysis.replay:main',
    'gait_metrics': 'robbit_analysis.gait_metrics:main',
    'view': 'robbit_analysis.view:main',
    'animate': 'robbit_analysis.animate:main',
}

robbit_setup(
    'robbit_analysis',
    'Robbit analysis: bags, replay, gait metrics, return map, fixed points, sweeps.',
    EXECUTABLES,
)
