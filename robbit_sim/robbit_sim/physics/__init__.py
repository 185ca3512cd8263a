"""ROS-free physics core of robbit_sim: parameters, foot shape, contact solver, simulator.

```python
from robbit_sim.physics import RobotParams, Simulator
sim = Simulator(RobotParams(), n=900)
sim.step(torque=0.16, brake=False)
```
See docs/model.md for the model and the modelling decisions.
"""

from .contact import solve_contact
from .params import BRAKE_MODELS, MASS_MODELS, RobotParams
from .shape import ContactShape, OffCentredDisc
from .simulator import Simulator, StepInfo
from .stance import rolling_state

__all__ = [
    'BRAKE_MODELS',
    'MASS_MODELS',
    'ContactShape',
    'OffCentredDisc',
    'RobotParams',
    'Simulator',
    'StepInfo',
    'rolling_state',
    'solve_contact',
]
