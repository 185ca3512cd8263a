"""A parameter as data, ROS-free: the tables nodes declare from (``params.declare_all``).

Tables of :class:`ParamSpec` can be read by tests, docs and ROS-free cores without a node
(``robbit_sim.sim_params``: sim_node, mocap_node; the recorder, gait_metrics, view).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class ParamSpec:
    """One parameter. `low`/`high` give the inclusive range (None: no range)."""

    name: str
    default: object
    unit: str
    description: str
    low: float | int | None = None
    high: float | int | None = None
    read_only: bool = False
    choices: tuple[str, ...] = ()

    def describe(self) -> str:
        text = self.description
        if self.unit:
            text += f' [{self.unit}]'
        if self.choices:
            text += f' (one of: {", ".join(self.choices)})'
        return text


def defaults(specs) -> dict:
    return {s.name: s.default for s in specs}
