"""The paper's theory as tools: return map, fixed points, stability and the cube comparison.

ROS-free: every function takes arrays of states and controls and evaluates them together.
backend='numba' (default) runs the cycles and the fixed-point search in compiled kernels
(`compiled`: one cycle per cell on scalars, stance stepped in lanes); backend='numpy' is the
vectorised reference. Both give the same results to round-off.

- `return_map`: one cycle Gamma of the no-slip model (paper eqs 5, 7-15).
- `fixed_points`: take-off state from (angle, energy), fixed-point control beta* (eq 16).
- `stability`: linearised map (eq 18) by finite differences, |lambda|max, period-k of unstable
  points by iterating the map.
- `cube`: the impulse-actuated cube of eqs 20-21.
"""

from robbit_analysis.theory.cube import (
    cube_impulse_per_distance,
    cube_speed,
    cube_takeoff_energy,
    cube_takeoff_impulse,
)
from robbit_analysis.theory.return_map import MapParams, MapResult, return_map, takeoff_energy

__all__ = [
    'MapParams',
    'MapResult',
    'cube_impulse_per_distance',
    'cube_speed',
    'cube_takeoff_energy',
    'cube_takeoff_impulse',
    'return_map',
    'takeoff_energy',
]
