"""Parameter declaration with descriptors (unit in the description, ranges, read-only), and
the start-up checks every Robbit node shares.

Every Robbit node declares its parameters through :func:`declare` so every parameter
carries its contract; cross-parameter checks stay in each node's set-parameters callback,
registered before the declarations so that YAML values are checked too.

Start-up (every Robbit node, robbit_sim/analysis/bringup included):

- :func:`init` replaces ``rclpy.init``: each ``--params-file`` must be YAML that holds
  parameters (:func:`check_params_file`), and an argument rcl refuses becomes one line.
- :class:`RobbitNode` (the nodes' base class) accepts an integer literal for a double
  parameter, as ROS users write it (``-p torque:=0``, ``impulse_limit: 0`` in YAML, ``ros2
  param set ... 1``): the value is converted before the type and range checks.
- :meth:`RobbitNode.check_overrides`, once every parameter is declared, refuses a name the
  node does not know (rclpy would ignore it) and names the node and the parameter.
- A node that cannot start logs the reason as one FATAL line (:func:`startup_failed`), the
  line `stack` shows on screen, and exits non-zero without a traceback.
"""

from __future__ import annotations

import difflib
import pathlib
import re
import sys

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
    SetParametersResult,
)
import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import Executor, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter

EXECUTORS = ('events', 'single_threaded')
# Overrides rclpy itself consumes without a declaration (QoS overrides of publishers).
_IMPLICIT_PREFIXES = ('qos_overrides.',)


class StartupError(Exception):
    """A node cannot start; the message is the one-line reason (it names the node)."""


# What a node's main() catches at start-up to log one line instead of a traceback.
STARTUP_ERRORS = (StartupError, ParameterException)


_RCLPY_REFUSAL = re.compile(
    r'Invalid parameter value \((.*)\) for parameter\. Reason: (.*): (\S+)'
)


def startup_failed(node_name: str, error: Exception, code: int = 1):
    """Log ``error`` as the node's one FATAL line and exit with ``code`` (no traceback)."""
    text = ' '.join(str(error).split()) or type(error).__name__
    refused = _RCLPY_REFUSAL.fullmatch(text)
    if refused:  # rclpy's wording of a rejected value, shortened
        value, reason, name = refused.groups()
        text = f'parameter {name} = {value} refused: {reason}'
    if not text.startswith(f'{node_name}:'):
        text = f'{node_name}: {text}'
    rclpy.logging.get_logger(node_name).fatal(text)
    raise SystemExit(code) from None


def params_files(args=None) -> list[str]:
    """The ``--params-file`` paths of a command line (``args``; None: sys.argv)."""
    argv = list(sys.argv if args is None else args)
    files = []
    for index, arg in enumerate(argv):
        if arg == '--params-file' and index + 1 < len(argv):
            files.append(argv[index + 1])
    return files


def check_params_file(path) -> int:
    """Number of parameters in a ROS 2 parameter file; StartupError with the reason if it
    is missing, not YAML, or holds no parameters (e.g. a bare string).

    The format: node names (or namespaces nesting them, or wildcards such as ``/**``) mapping
    to ``ros__parameters: {name: value}`` (nested mappings are dotted names).
    """
    import yaml

    try:
        with open(path, encoding='utf-8') as stream:
            data = yaml.safe_load(stream)
    except FileNotFoundError:
        raise StartupError(f'parameter file {path}: no such file') from None
    except (OSError, UnicodeDecodeError) as error:
        raise StartupError(f'parameter file {path}: cannot read it ({error})') from None
    except yaml.YAMLError as error:
        mark = getattr(error, 'problem_mark', None)
        where = f' at line {mark.line + 1}, column {mark.column + 1}' if mark else ''
        problem = getattr(error, 'problem', None) or str(error).splitlines()[0]
        raise StartupError(f'parameter file {path}: not valid YAML{where}: {problem}') from None
    expected = "expected '<node name>: {ros__parameters: {<name>: <value>}}'"
    if data is None:
        raise StartupError(f'parameter file {path} is empty: it holds no parameters; {expected}')
    if not isinstance(data, dict):
        raise StartupError(
            f'parameter file {path} holds no parameters: it is a {_yaml_kind(data)} '
            f'({_short(data)}), not a mapping of node names; {expected}'
        )

    def count(section: dict, where: str) -> int:
        found = 0
        for key, value in section.items():
            if key == 'ros__parameters':
                if not isinstance(value, dict):
                    raise StartupError(
                        f'parameter file {path}: {where}ros__parameters is a '
                        f'{_yaml_kind(value)}, not a mapping of parameter names to values'
                    )
                found += _count_leaves(value)
            elif isinstance(value, dict):
                found += count(value, f'{where}{key}/')
            else:
                raise StartupError(
                    f"parameter file {path}: '{where}{key}' is {_short(value)}, neither a node "
                    f'(with ros__parameters) nor a namespace; {expected}'
                )
        return found

    found = count(data, '')
    if not found:
        raise StartupError(f'parameter file {path} holds no parameters; {expected}')
    return found


def params_file_sections(path) -> list[str]:
    """The node sections of a parameter file (checked first, check_params_file) as rcl reads
    them: nested namespaces joined, a leading '/' added (``/robbit/sim_node``, ``/**``)."""
    import yaml

    check_params_file(path)
    with open(path, encoding='utf-8') as stream:
        data = yaml.safe_load(stream)
    sections = []

    def walk(section: dict, where: str) -> None:
        for key, value in section.items():
            if key == 'ros__parameters':
                sections.append(where or '/')
            elif isinstance(value, dict):
                walk(value, f'{where}/{str(key).strip("/")}')

    walk(data, '')
    return sections


def params_file_values(path, node: str) -> dict:
    """The values a parameter file gives the fully qualified ``node`` ({dotted name: value}),
    every matching section in file order (a later one overrides)."""
    import yaml

    with open(path, encoding='utf-8') as stream:
        data = yaml.safe_load(stream)
    values: dict = {}

    def flatten(mapping: dict, prefix: str = '') -> None:
        for key, value in mapping.items():
            if isinstance(value, dict):
                flatten(value, f'{prefix}{key}.')
            else:
                values[f'{prefix}{key}'] = value

    def walk(section: dict, where: str) -> None:
        for key, value in section.items():
            if key == 'ros__parameters':
                if section_matches(where or '/', node):
                    flatten(value)
            elif isinstance(value, dict):
                walk(value, f'{where}/{str(key).strip("/")}')

    walk(data, '')
    return values


def section_matches(section: str, node: str) -> bool:
    """Whether a parameter-file section (``/robbit/sim_node``, ``/**/sim_node``, ``/*/x``)
    applies to the fully qualified node name ``node``, with rcl's wildcards: ``*`` one name
    token, ``**`` any number of them."""
    pattern = ''
    for token in section.strip('/').split('/'):
        if token == '**':
            pattern += '(/[^/]+)*'
        elif token == '*':
            pattern += '/[^/]+'
        else:
            pattern += '/' + re.escape(token).replace(r'\*', '[^/]*')
    return re.fullmatch(pattern or '/', node) is not None


def _count_leaves(mapping: dict) -> int:
    return sum(_count_leaves(v) if isinstance(v, dict) else 1 for v in mapping.values())


def _yaml_kind(value) -> str:
    if isinstance(value, list):
        return 'list'
    if isinstance(value, dict):
        return 'mapping'
    if isinstance(value, str):
        return 'string'
    if isinstance(value, bool):
        return 'boolean'
    if isinstance(value, (int, float)):
        return 'number'
    return type(value).__name__


def _short(value, limit: int = 40) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + '...'


HELP_FLAGS = ('-h', '--help')


def answer_help(node_name: str, args=None) -> None:
    """A node given -h/--help (before any --ros-args) prints how to run it and exits 0, before
    anything starts (robbit-recorder --help wrote runs/run.mcap)."""
    argv = list(sys.argv if args is None else args)
    own = argv[1 : argv.index('--ros-args')] if '--ros-args' in argv else argv[1:]
    if not any(flag in own for flag in HELP_FLAGS):
        return
    script = pathlib.Path(argv[0]).resolve() if argv else pathlib.Path(node_name)
    executable, package = script.name, script.parent.name  # <prefix>/lib/<package>/<exe>
    summary = _entry_doc(executable)
    print(
        f'usage: ros2 run {package or "<package>"} {executable} [--ros-args '
        f'[-r __ns:=/robbit] [--params-file FILE] [-p NAME:=VALUE ...]]\n'
        f'       (robbit-{executable.replace("_", "-")} takes the same arguments)\n\n'
        + (f'{summary}\n\n' if summary else '')
        + f'Parameters: each with its unit, range and default in `ros2 param describe '
        f'/robbit/{node_name} NAME` while it runs, and in the docs (docs/design.md lists where '
        'each node is documented); unknown names are refused at start.'
    )
    raise SystemExit(0)


def _entry_doc(executable: str) -> str:
    """The first paragraph of the docstring of the module behind a console script."""
    import importlib
    import importlib.metadata

    try:
        points = importlib.metadata.entry_points(group='console_scripts')
        module = next(p.module for p in points if p.name == executable)
        doc = importlib.import_module(module).__doc__ or ''
    except (StopIteration, ImportError, ValueError):
        return ''
    return doc.strip().split('\n\n')[0]


def init(node_name: str, args=None, **init_kwargs) -> None:
    """``rclpy.init`` after checking each ``--params-file``; StartupError (one line) instead
    of rcl's "Failed to parse global arguments" traceback. -h/--help: how to run the node,
    nothing started (:func:`answer_help`)."""
    answer_help(node_name, args)
    for path in params_files(args):
        check_params_file(path)
    from robbit_common.supervision import watch_supervisor

    watch_supervisor()  # started by the stack or ros2 launch: go when it goes
    try:
        rclpy.init(args=args, **init_kwargs)
    except Exception as error:  # RCLError / RuntimeError from rcl argument parsing
        raise StartupError(f'{node_name}: {_rcl_reason(error)}') from None


def _rcl_reason(error: Exception) -> str:
    """rcl's message without its source locations (', at /path/file.c:123')."""
    text = re.sub(r',? at [^ ,]+\.c(pp)?:\d+', '', str(error))
    return ' '.join(text.split())


class RobbitNode(Node):
    """rclpy Node with the Robbit start-up rules (module docstring): integers are accepted
    for double parameters, and :meth:`check_overrides` refuses unknown parameter names."""

    def __init__(self, node_name: str, **kwargs) -> None:
        self._unused_parameters: set[str] = set()
        super().__init__(node_name, **kwargs)
        self.add_pre_set_parameters_callback(self._integers_for_doubles)
        self.add_on_set_parameters_callback(_fixed_at_start)

    def declare_parameters(self, namespace, parameters, ignore_override: bool = False):
        """Node.declare_parameters; an integer override of a double is converted first."""
        if not ignore_override:
            for parameter in parameters:
                name = f'{namespace}.{parameter[0]}' if namespace else parameter[0]
                default = parameter[1] if len(parameter) > 1 else None
                descriptor = parameter[2] if len(parameter) > 2 else None
                self._coerce_override(name, default, descriptor)
        return super().declare_parameters(namespace, parameters, ignore_override)

    def _coerce_override(self, name: str, default, descriptor) -> None:
        override = self._parameter_overrides.get(name)
        if override is None:
            return
        kind = _declared_type(default, descriptor)
        value = override.value
        if kind == ParameterType.PARAMETER_DOUBLE and _is_int(value):
            self._parameter_overrides[name] = Parameter(name, value=float(value))
        elif kind == ParameterType.PARAMETER_DOUBLE_ARRAY and _is_int_list(value):
            self._parameter_overrides[name] = Parameter(name, value=[float(v) for v in value])

    def _integers_for_doubles(self, params: list[Parameter]) -> list[Parameter]:
        """Pre-set callback: an integer for a declared double parameter becomes a double."""
        out = []
        for param in params:
            if self.has_parameter(param.name):
                kind = self.describe_parameter(param.name).type
                if kind == ParameterType.PARAMETER_DOUBLE and _is_int(param.value):
                    param = Parameter(param.name, value=float(param.value))
                elif kind == ParameterType.PARAMETER_DOUBLE_ARRAY and _is_int_list(param.value):
                    param = Parameter(param.name, value=[float(v) for v in param.value])
            out.append(param)
        return out

    def accept_unused_parameters(self, names) -> None:
        """Names this node knows but does not declare in this configuration (the serial
        options of a topic transport): the shared YAML may set them, check_overrides passes
        them."""
        self._unused_parameters.update(names)

    def unknown_overrides(self) -> list[str]:
        """Overridden names (--params-file or -p) that no declaration consumed."""
        return sorted(
            name
            for name in self._parameter_overrides
            if name not in self._parameters
            and name not in self._unused_parameters
            and not name.startswith(_IMPLICIT_PREFIXES)
        )

    def check_overrides(self) -> None:
        """StartupError naming the node and each unknown parameter (call after the last
        declaration); rclpy itself ignores an override nobody declares."""
        unknown = self.unknown_overrides()
        if not unknown:
            return
        known = sorted(set(self._parameters) | self._unused_parameters)
        parts = []
        for name in unknown:
            close = difflib.get_close_matches(name, known, n=1)
            parts.append(f"'{name}'" + (f" (did you mean '{close[0]}'?)" if close else ''))
        plural = 's' if len(unknown) > 1 else ''
        node = self.get_fully_qualified_name()
        raise StartupError(
            f'{self.get_name()}: unknown parameter{plural} {", ".join(parts)}: {node} '
            'declares no such parameter'
        )


# Parameters rclpy declares writable that a running node cannot take: its clock would switch
# under its watchdogs and stamps (issue 22: use_sim_time:=False was accepted on brake_trigger).
FIXED_AT_START = {
    'use_sim_time': 'the node clock (sim or wall time) is fixed at start: its watchdogs and '
    'stamps run on it; restart the node with -p use_sim_time:=...',
}


def _fixed_at_start(params) -> SetParametersResult:
    """On-set callback: refuse, with the reason, a change of a FIXED_AT_START parameter."""
    for param in params:
        reason = FIXED_AT_START.get(param.name)
        if reason is not None:
            return SetParametersResult(successful=False, reason=f'{param.name}: {reason}')
    return SetParametersResult(successful=True)


def _declared_type(default, descriptor) -> int:
    if isinstance(default, Parameter.Type):
        return default.value
    if descriptor is not None and descriptor.dynamic_typing:
        return ParameterType.PARAMETER_NOT_SET
    if isinstance(default, float):
        return ParameterType.PARAMETER_DOUBLE
    if (
        isinstance(default, (list, tuple))
        and default
        and all(isinstance(v, float) for v in default)
    ):
        return ParameterType.PARAMETER_DOUBLE_ARRAY
    return ParameterType.PARAMETER_NOT_SET


def _is_int(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_int_list(value) -> bool:
    return isinstance(value, (list, tuple)) and bool(value) and all(_is_int(v) for v in value)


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
    if (low is not None or high is not None) and not _is_number(default):
        raise TypeError(f'{name}: a range needs a float or int default')
    return node.declare_parameter(
        name, default, descriptor(default, description, low, high, read_only)
    ).value


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def descriptor(default, description: str, low=None, high=None, read_only=False, constraints=''):
    """ParameterDescriptor with the range as FloatingPointRange (float default) or
    IntegerRange (int default), the one way every Robbit parameter is described."""
    result = ParameterDescriptor(description=description, read_only=read_only)
    if low is not None and isinstance(default, float):
        result.floating_point_range = [
            FloatingPointRange(from_value=float(low), to_value=float(high), step=0.0)
        ]
    elif low is not None and _is_number(default):
        result.integer_range = [IntegerRange(from_value=int(low), to_value=int(high), step=1)]
    if constraints:
        result.additional_constraints = constraints
    return result


def declare_all(node: Node, specs) -> dict:
    """Declare a table of :class:`~robbit_common.param_spec.ParamSpec` (description with the
    unit, range, read_only, choices as additional constraints); returns name -> value."""
    declared = [
        (
            spec.name,
            spec.default,
            descriptor(
                spec.default,
                spec.describe(),
                spec.low,
                spec.high,
                spec.read_only,
                'one of: ' + ', '.join(repr(c) for c in spec.choices) if spec.choices else '',
            ),
        )
        for spec in specs
    ]
    return {p.name: p.value for p in node.declare_parameters('', declared)}


def check_choices(params, choices: dict[str, tuple[str, ...]]) -> SetParametersResult:
    """Reject a string parameter whose value is not one of its ``choices``."""
    for param in params:
        allowed = choices.get(param.name)
        if allowed and param.value not in allowed:
            names = ', '.join(map(repr, allowed))
            return SetParametersResult(
                successful=False, reason=f'{param.name} {param.value!r} is not one of {names}'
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


def run_node(
    name: str,
    node_class,
    spin,
    args=None,
    *,
    code: int = 1,
    errors: tuple = (),
    own_signals: bool = True,
    on_exit=None,
) -> None:
    """The one Jazzy ``main()`` of a Robbit node: start-up checks, spin, clean shutdown.

    ``init`` (params files checked), ``node_class()`` and ``check_overrides``; a start-up
    failure (a StartupError, ValueError or one of ``errors``) is one FATAL line and exit
    ``code``.  ``spin(node, stopped)`` runs until it returns; with ``own_signals`` SIGINT and
    SIGTERM only set ``stopped`` (an exception raised from a signal handler inside rclpy's C++
    take comes out as a RuntimeError and a traceback instead), else rclpy's handlers raise
    KeyboardInterrupt.  Then ``on_exit(node)`` (a last log line), ``destroy_node`` and shutdown.
    """
    from rclpy.executors import ExternalShutdownException
    from rclpy.signals import SignalHandlerOptions

    from robbit_common.stop_flag import StopFlag, stop_on_signals

    stop = StopFlag()
    options = {'signal_handler_options': SignalHandlerOptions.NO} if own_signals else {}
    try:
        init(name, args, **options)
    except STARTUP_ERRORS as error:
        startup_failed(name, error, code)
    if own_signals:
        stop_on_signals(stop)
    else:
        import signal

        # rclpy takes SIGINT and SIGTERM; a closed terminal (SIGHUP) stops the node the same way
        signal.signal(signal.SIGHUP, signal.default_int_handler)
    node = None
    try:
        try:
            node = node_class()
            node.check_overrides()
        except (*STARTUP_ERRORS, ValueError, *errors) as error:
            startup_failed(name, error, code)
        spin(node, stop.is_set)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            if on_exit is not None:
                on_exit(node)
            node.destroy_node()
        rclpy.try_shutdown()
