"""Node counters on ``/diagnostics``, the ROS convention, and a ROS-free reader of them.

Every Robbit node reports what it counts (messages published and received per topic, watchdog
and stale-encoder trips, the sim's slips, the recorder's losses) as one
``diagnostic_msgs/DiagnosticStatus`` in a ``DiagnosticArray`` on the absolute topic
``/diagnostics``, where ``ros2 topic echo``, rqt_robot_monitor and the diagnostic aggregator
find it, and where the stack's monitor reads the figures of its health line and run summary
(instead of parsing log files, which a full disk silences).

- :class:`NodeDiagnostics` ``(node, *, period=1.0)``: the publisher (QoS as
  diagnostic_updater's: reliable, volatile, keep last 1) and a steady-clock timer at ``period``
  s of wall time, so a node keeps reporting while sim time stands still. ``add_values(fn)``:
  ``fn()`` returns a dict of counters merged into the status values at each publish;
  ``set_status(fn)``: ``fn()`` returns ``(level, message)``, level one of :data:`OK`,
  :data:`WARN`, :data:`ERROR`, :data:`STALE` (int or the message's byte); ``publish()`` sends
  at once (a node calls it once more at shutdown, with ``wait`` > 0, so that its final counters
  reach the readers before it exits; ``final=True`` adds ``final: 1``, the mark of a node's last,
  complete report). The status is named after the node's fully qualified
  name (``/robbit/sim_node``), hardware_id ``robbit``.
- :func:`parse_array` ``(msg) -> {name: {'level', 'message', 'hardware_id', key: value, ...}}``:
  no rclpy needed (any object with the message's fields); values that read as numbers come
  back as int or float, the rest as text.

rclpy is imported only by NodeDiagnostics, so readers (robbit_bringup.health) stay ROS-free.
"""

from __future__ import annotations

from collections.abc import Callable
import math
import re

TOPIC = '/diagnostics'
HARDWARE_ID = 'robbit'
OK, WARN, ERROR, STALE = 0, 1, 2, 3
LEVEL_NAMES = {OK: 'OK', WARN: 'WARN', ERROR: 'ERROR', STALE: 'STALE'}
RESERVED_KEYS = frozenset(('level', 'message', 'hardware_id', 'final'))
_INT = re.compile(r'[+-]?\d+')


def level_byte(level) -> bytes:
    """The DiagnosticStatus.level byte of ``level`` (0..3, or already a byte)."""
    if isinstance(level, (bytes, bytearray)):
        value = level[0] if len(level) == 1 else -1
    else:
        value = int(level)
    if value not in LEVEL_NAMES:
        raise ValueError(
            f'diagnostic level must be OK, WARN, ERROR or STALE (0..3), not {level!r}'
        )
    return bytes((value,))


def format_value(value) -> str:
    """A counter as the text of a KeyValue: ints as ints, floats with enough digits."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else str(value)
    return str(value)


def parse_value(text: str):
    """KeyValue text back to int or float where it reads as a number, else the text."""
    if _INT.fullmatch(text):
        return int(text)
    try:
        return float(text)
    except ValueError:
        return text


def parse_array(msg) -> dict[str, dict]:
    """Every status of a DiagnosticArray: name -> {'level': int, 'message', 'hardware_id',
    and each value by its key}. Works on the rclpy message or any object shaped like it."""
    out: dict[str, dict] = {}
    for status in msg.status:
        level = status.level
        entry = {
            'level': level[0] if isinstance(level, (bytes, bytearray)) else int(level),
            'message': status.message,
            'hardware_id': status.hardware_id,
        }
        for pair in status.values:
            entry[pair.key] = parse_value(pair.value)
        out[status.name] = entry
    return out


class NodeDiagnostics:
    """One DiagnosticStatus for ``node`` on /diagnostics, every ``period`` s of wall time."""

    def __init__(self, node, *, period: float = 1.0) -> None:
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
        from rclpy.clock import Clock, ClockType

        from robbit_common.qos import contract_qos

        if not (period > 0.0 and math.isfinite(period)):
            raise ValueError(f'diagnostics period must be a positive number of seconds: {period}')
        self._node = node
        self._array_type, self._status_type, self._pair_type = (
            DiagnosticArray,
            DiagnosticStatus,
            KeyValue,
        )
        self._value_sources: list[Callable[[], dict]] = []
        self._status_source: Callable[[], tuple] | None = None
        self._failed: set[str] = set()  # sources whose failure was logged once
        self.name = node.get_fully_qualified_name()
        self.published = 0
        self.publisher = node.create_publisher(DiagnosticArray, TOPIC, contract_qos(TOPIC, 1))
        self.timer = node.create_timer(
            period, self._on_timer, clock=Clock(clock_type=ClockType.STEADY_TIME)
        )

    def add_values(self, fn: Callable[[], dict]) -> None:
        """``fn()`` -> {key: counter}, merged into the values at each publish (later wins)."""
        self._value_sources.append(fn)

    def set_status(self, fn: Callable[[], tuple]) -> None:
        """``fn()`` -> (level, message) of the status (default: OK, 'running')."""
        self._status_source = fn

    def _on_timer(self) -> None:
        self.publish()

    def _source_failed(self, fn, error: Exception) -> str:
        what = f'{getattr(fn, "__qualname__", fn)}: {type(error).__name__}: {error}'
        if what not in self._failed:
            self._failed.add(what)
            self._node.get_logger().error(f'diagnostics: {what}')
        return what

    def status(self):
        """The DiagnosticStatus as it would go out now."""
        status = self._status_type()
        status.name = self.name
        status.hardware_id = HARDWARE_ID
        level, message = OK, 'running'
        problems = []
        if self._status_source is not None:
            try:
                level, message = self._status_source()
            except Exception as error:  # a report must never take the node down
                problems.append(self._source_failed(self._status_source, error))
        values: dict = {}
        for fn in self._value_sources:
            try:
                values.update(fn())
            except Exception as error:
                problems.append(self._source_failed(fn, error))
        clash = RESERVED_KEYS & set(values)
        if clash:
            problems.append(f'reserved value keys {sorted(clash)} dropped')
            for key in clash:
                del values[key]
        if problems:
            level, message = ERROR, 'diagnostics failed: ' + '; '.join(problems)
        status.level = level_byte(level)
        status.message = str(message)
        status.values = [
            self._pair_type(key=str(key), value=format_value(value))
            for key, value in values.items()
        ]
        return status

    def publish(self, wait: float = 0.0, final: bool = False) -> bool:
        """Send the status now; with ``wait`` > 0 wait up to that long (wall time) for every
        matched reader to acknowledge it (the last report before the node exits); ``final``
        marks the node's last report (value ``final`` = 1), so a reader knows its counts are
        complete. False when it could not be sent (the context is already shut down)."""
        msg = self._array_type()
        try:
            msg.header.stamp = self._node.get_clock().now().to_msg()
            status = self.status()
            if final:
                status.values.append(self._pair_type(key='final', value='1'))
            msg.status = [status]
            self.publisher.publish(msg)
            self.published += 1
            if wait > 0.0:
                from rclpy.duration import Duration

                self.publisher.wait_for_all_acked(Duration(nanoseconds=int(wait * 1e9)))
        except Exception:  # shutting down: the context or the publisher is gone
            return False
        return True
