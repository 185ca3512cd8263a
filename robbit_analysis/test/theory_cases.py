"""The return-map cases test_theory.py and test_theory_compiled.py share (a plain module beside
them: pytest's append import mode puts this directory on sys.path)."""

import numpy as np

from robbit_analysis.theory.return_map import MapParams

# the theory's torque T acts on the flywheel (paper II-C): the map in that reading
P = MapParams.default(torque_reference='flywheel')
# Take-off states (angle [rad], energy [J]) with stable fixed points inside Table I's control
# ranges (found by the grid; the tests check the properties, not these numbers).
STATES = np.array([[-0.5, 0.3], [-1.1, 0.8], [-0.6, 0.9]])
