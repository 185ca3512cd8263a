"""The `main()` of the two drivers: spin until Ctrl-C/SIGTERM, then make the hardware safe.

rclpy's own SIGINT handler would shut the context down before `finally` could still publish
the zero-torque/zero-current command, so the drivers take the signals themselves. SIGINT and
SIGTERM only set a flag, and the loop spins with a timeout and leaves when it is set: an
exception raised from the handler (the KeyboardInterrupt of Python's default handler) lands
wherever the interpreter happens to be, and inside a callback dispatched by the C++ events
executor it came out as `RuntimeError: Unable to convert call argument '0' to Python object`
or a "timers callback" exception, exit 1 (issue 13 item 4). `node.stop()` runs on every way
out, its steps each guarded, so a serial link is made safe even when the ROS context is gone.
"""

from __future__ import annotations

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.signals import SignalHandlerOptions

from robbit_common import params
from robbit_common.params import STARTUP_ERRORS, make_executor, startup_failed
from robbit_common.stop_flag import stop_on_signals


def stamp_after(now, last):
    """A shutdown command's stamp: the node clock, but never before the last command's stamp
    (+1 ns). Commands carry their sample's stamp, finer than the 100 Hz /clock, so "now" can
    be earlier, and a bag (log time = stamp) would then show the zero before the last current
    and the run ending with the motor on."""
    if (now.sec, now.nanosec) > (last.sec, last.nanosec):
        return now
    later = type(last)()
    later.sec, later.nanosec = divmod(last.sec * 1_000_000_000 + last.nanosec + 1, 1_000_000_000)
    return later


def safe_steps(node, *steps) -> None:
    """Run each shutdown step even if an earlier one failed; log what failed."""
    for step in steps:
        try:
            step()
        except Exception as exc:  # shutdown must go on to the next step
            node.get_logger().error(f'on shutdown: {getattr(step, "__qualname__", step)}: {exc}')


def run_driver(node_class, node_name: str, args=None) -> None:
    try:
        params.init(node_name, args, signal_handler_options=SignalHandlerOptions.NO)
    except STARTUP_ERRORS as exc:
        startup_failed(node_name, exc)
    stop = stop_on_signals()
    node = None
    try:
        try:
            node = node_class()
            executor = make_executor(node)
            node.check_overrides()
        except (*STARTUP_ERRORS, ValueError) as exc:
            # A rejected start-up value (YAML or -p): one FATAL line, exit 1, no traceback.
            startup_failed(node_name, exc)
        while rclpy.ok() and not stop.is_set():
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.stop()
            node.destroy_node()
        rclpy.try_shutdown()
