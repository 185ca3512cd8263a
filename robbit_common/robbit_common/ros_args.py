"""``--ros-args`` values as rcl parses them, ROS-free: one writer for the stack's node commands
(robbit_bringup.graph) and the tests' node processes (robbit_common.testing)."""

from __future__ import annotations


def format_parameter(value) -> str:
    """``value`` as the right-hand side of ``-p name:=value`` (YAML: true/false, [a,b])."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, (list, tuple)):
        return '[' + ','.join(format_parameter(v) for v in value) + ']'
    return str(value)


def parse_parameter_value(text: str):
    """The value of ``-p name:=text`` as rcl reads it (YAML: 0.5, true, [1,2], 'text')."""
    import yaml

    try:
        return yaml.safe_load(text)
    except yaml.YAMLError:
        return text
