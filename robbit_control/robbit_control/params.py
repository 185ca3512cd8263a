"""Parameter declaration with descriptors (unit in the description, ranges, read-only).

Both robbit_control nodes declare their parameters through :func:`declare` so every parameter
carries its contract; cross-parameter checks stay in each node's set-parameters callback,
registered before the declarations so that YAML values are checked too.
"""

from __future__ import annotations

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.executors import Executor, SingleThreadedExecutor
from rclpy.node import Node

EXECUTORS = ('events', 'single_threaded')


def declare(
    node: Node,
    name: str,
    default,
    description: str,
    *,
    low=None,
    high=None,
    read_only: bool = False,
    choices: tuple[str, ...] = (),
):
    """Declare ``name`` with a typed default and a descriptor; returns the effective value.

    ``low``/``high`` become a FloatingPointRange (float default) or IntegerRange (int default);
    ``choices`` are listed in the description (checked by :func:`check_choices`).
    """
    if choices:
        description = f'{description} (one of: {", ".join(choices)})'
    descriptor = ParameterDescriptor(description=description, read_only=read_only)
    if low is not None or high is not None:
        if isinstance(default, float):
            descriptor.floating_point_range = [
                FloatingPointRange(from_value=float(low), to_value=float(high), step=0.0)
            ]
        elif isinstance(default, int) and not isinstance(default, bool):
            descriptor.integer_range = [
                IntegerRange(from_value=int(low), to_value=int(high), step=1)
            ]
        else:
            raise TypeError(f'{name}: a range needs a float or int default')
    return node.declare_parameter(name, default, descriptor).value


def check_choices(params, choices: dict[str, tuple[str, ...]]) -> SetParametersResult:
    """Reject a string parameter whose value is not one of its ``choices``."""
    for param in params:
        allowed = choices.get(param.name)
        if allowed and param.value not in allowed:
            return SetParametersResult(
                successful=False,
                reason=f"{param.name} '{param.value}' is not one of {', '.join(allowed)}",
            )
    return SetParametersResult(successful=True)


def pending(node: Node, params, name: str):
    """The value ``name`` will have once ``params`` are applied; None while it is undeclared.

    Cross-parameter checks skip a pair until both are declared: the later declaration sees
    the other's real (YAML) value, so declaration order never rejects a valid file.
    """
    for param in params:
        if param.name == name:
            return param.value
    if node.has_parameter(name):
        return node.get_parameter(name).value
    return None


def make_executor(node: Node) -> Executor:
    """The executor named by the node's read-only ``executor`` parameter, with the node added.

    ``events`` is rclpy's experimental C++ EventsExecutor (in Jazzy's rclpy since 7.1.x): it
    dispatches a callback without rebuilding a Python wait set, the largest share of a
    1 kHz node's CPU time with the SingleThreadedExecutor. Both run callbacks one at a time.
    """
    kind = declare(node, 'executor', 'events', 'rclpy executor', read_only=True, choices=EXECUTORS)
    if kind not in EXECUTORS:
        raise ValueError(f"executor '{kind}' is not one of {', '.join(EXECUTORS)}")
    executor = None
    if kind == 'events':
        try:
            from rclpy.experimental import EventsExecutor
        except ImportError:
            node.get_logger().warning('no rclpy EventsExecutor here: single_threaded instead')
        else:
            executor = EventsExecutor(context=node.context)
    if executor is None:
        executor = SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    return executor
