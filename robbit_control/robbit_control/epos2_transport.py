"""motor_driver ``transport: epos2``: the EPOS2 over its serial protocol (docs/hardware.md).

:class:`Epos2Transport` runs the EPOS2 cycle (:meth:`robbit_control.epos2.Epos2Device.cycle`:
write 0x2030, read position, velocity, current, statusword) in a thread of its own, at most
``poll_rate`` cycles per second (0: as fast as the link allows). Each cycle writes the latest
setpoint handed over by :meth:`send` and passes the feedback to the node's ``on_feedback``,
the same path as ``hw/motor/feedback`` in the topic transport, so ``encoder`` and
``motor/state`` come out the same way (stamped with the node clock at the read).

Errors: any link or device error zeroes the current (``Epos2Device`` writes 0 mA with one
quick try), :attr:`fault` holds the message for ``motor/state.fault``, and the thread retries
the bring-up every ``recovery_period`` s (wall clock) until it succeeds. :meth:`close` stops
the thread, writes 0 mA and the shutdown controlword. The setpoint watchdog stays in the node.

The transport declares its own parameters on the node (only when it is selected).
"""

from __future__ import annotations

from collections.abc import Callable
import threading
import time

from rclpy.node import Node

from robbit_common.params import declare
from robbit_control.epos2 import FRAMING_V1, FRAMING_V2, Epos2Client, Epos2Device, Epos2Error
from robbit_control.seams import MotorFeedback
from robbit_control.serial_port import prefer_io_threads

FRAMINGS = (FRAMING_V1, FRAMING_V2)
REPORT_PERIOD = 5.0  # [s] wall clock


def declare_parameters(node: Node) -> dict:
    """Declare the transport's parameters (read-only, with descriptors); returns the values."""
    values = {
        'port': declare(
            node,
            'port',
            '/dev/ttyUSB0',
            'EPOS2 serial port (device path or pyserial URL; prefer /dev/serial/by-id/...)',
            read_only=True,
        ),
        'baud': declare(
            node,
            'baud',
            115200,
            'EPOS2 baud rate [bit/s] (RS232: 115200; USB V2 framing: 1000000)',
            low=1200,
            high=4_000_000,
            read_only=True,
        ),
        'node_id': declare(
            node, 'node_id', 1, 'EPOS2 CAN node id (V2 framing)', low=1, high=127, read_only=True
        ),
        'framing': declare(
            node,
            'framing',
            FRAMING_V1,
            'EPOS2 serial framing',
            read_only=True,
            choices=FRAMINGS,
        ),
        'poll_rate': declare(
            node,
            'poll_rate',
            1000.0,
            'upper bound on EPOS2 cycles per second [Hz, wall clock]; 0: as fast as the link '
            'allows (achieved: motor/state.cycle_rate)',
            low=0.0,
            high=10000.0,
            read_only=True,
        ),
        'timeout': declare(
            node,
            'timeout',
            0.5,
            'EPOS2 wait per byte / frame [s] (maxon default 0.5)',
            low=0.001,
            high=10.0,
            read_only=True,
        ),
        'retries': declare(
            node,
            'retries',
            3,
            'extra attempts per EPOS2 transaction on a link-level error',
            low=0,
            high=20,
            read_only=True,
        ),
        'resync_delay': declare(
            node,
            'resync_delay',
            0.5,
            'pause after a timeout before a retry [s] (> the EPOS2 RS232 frame timeout 0x2005)',
            low=0.0,
            high=10.0,
            read_only=True,
        ),
        'recovery_period': declare(
            node,
            'recovery_period',
            1.0,
            'after a link/device error: retry the bring-up every this long [s, wall clock]',
            low=0.01,
            high=60.0,
            read_only=True,
        ),
    }
    if values['framing'] not in FRAMINGS:
        raise ValueError(f"framing '{values['framing']}' is not one of {', '.join(FRAMINGS)}")
    return values


class Epos2Transport:
    """MotorTransport over the EPOS2 serial protocol; the cycle runs in its own thread."""

    def __init__(
        self,
        node: Node,
        on_feedback: Callable[[MotorFeedback], None],
        device: Epos2Device | None = None,
        **options,
    ) -> None:
        self._node = node
        self._log = node.get_logger()
        self._on_feedback = on_feedback
        values = declare_parameters(node)
        values.update(options)
        self.poll_rate = float(values['poll_rate'])
        self.recovery_period = float(values['recovery_period'])
        self.port = values['port']
        if device is None:
            client = Epos2Client(
                values['port'],
                baud=int(values['baud']),
                node_id=int(values['node_id']),
                framing_name=values['framing'],
                timeout=float(values['timeout']),
                retries=int(values['retries']),
                resync_delay=float(values['resync_delay']),
            )
            max_ma = 5000
            if node.has_parameter('current_limit'):
                max_ma = round(node.get_parameter('current_limit').value * 1000.0)
            device = Epos2Device(client, max_current_ma=max_ma)
        self.device = device
        self._lock = threading.Lock()
        self._setpoint_ma = 0
        self._fault = f'EPOS2 {self.port}: not brought up yet'
        self._stop = threading.Event()
        self.bring_ups = 0
        self.failures = 0
        self._cause = ''  # the cycle error that started a recovery
        self._last_logged = ''
        self._next_report = time.monotonic() + REPORT_PERIOD
        self._report_time = time.monotonic()
        self._report_cycles = 0
        self._slowest_cycle = 0.0
        self.last_report = ''
        prefer_io_threads()
        self._thread = threading.Thread(target=self._run, name='epos2-cycle', daemon=True)
        self._thread.start()

    # ------------------------------------------------------------------ MotorTransport
    def send(self, current_ma: int, stamp=None) -> None:
        """Latest setpoint [mA]; written at the next cycle (the stamp does not cross)."""
        with self._lock:
            self._setpoint_ma = int(current_ma)

    @property
    def cycle_rate(self) -> float:
        return self.device.cycle_rate if self.device.enabled else 0.0

    @property
    def fault(self) -> str:
        with self._lock:
            return self._fault

    def close(self, timeout: float = 2.0) -> None:
        """Stop the cycle, then 0 mA and controlword shutdown (best effort), close the port."""
        with self._lock:
            self._setpoint_ma = 0
        self._stop.set()
        self._thread.join(timeout)
        try:
            confirmed = self.device.shutdown()
        finally:
            self.device.client.close()
        if confirmed:
            self._log.info('EPOS2: zero current and shutdown acknowledged')
        else:
            self._log.warning('EPOS2: zero current on close NOT confirmed (link down)')

    # ------------------------------------------------------------------ thread
    def _set_fault(self, text: str) -> None:
        with self._lock:
            self._fault = text

    def _bring_up(self) -> bool:
        try:
            if self.bring_ups or self.failures:
                self.device.recover()
            else:
                self.device.bring_up()
        except Epos2Error as exc:
            fault = self.device.fault or str(exc)
            if fault != self._last_logged:
                self._last_logged = fault
                self._log.error(
                    f'EPOS2 {self.port}: {fault}; retrying every {self.recovery_period:g} s'
                )
            cause = f'{self._cause}; ' if self._cause else ''
            self._set_fault(f'EPOS2 {self.port}: {cause}{fault} (retrying)')
            return False
        self.bring_ups += 1
        self._cause = self._last_logged = ''
        self._set_fault('')
        self._log.info(
            f'EPOS2 {self.port}: operation enabled in current mode'
            + (f' (recovered, bring-up {self.bring_ups})' if self.bring_ups > 1 else '')
        )
        return True

    def _report(self, now: float) -> None:
        """Every REPORT_PERIOD s: cycles/s and transaction latency (debug: 'ros2 run ...
        --log-level debug'; info when a cycle took longer than 50 ms)."""
        stats = self.device.client.stats
        latencies = sorted(stats.latencies)
        stats.latencies.clear()
        cycles = self.device.cycles - self._report_cycles
        rate = cycles / max(now - self._report_time, 1e-9)
        self._report_cycles, self._report_time = self.device.cycles, now
        self._next_report = now + REPORT_PERIOD
        slow = self._slowest_cycle
        self._slowest_cycle = 0.0
        if not latencies:
            return
        p50 = latencies[len(latencies) // 2]
        text = (
            f'EPOS2 {rate:.0f} cycles/s; transaction p50 {p50 * 1e3:.2f} ms, '
            f'max {latencies[-1] * 1e3:.1f} ms; slowest cycle {slow * 1e3:.1f} ms; '
            f'{stats.retries} retries, {stats.timeouts} timeouts'
        )
        self.last_report = text
        if slow > 0.05:
            self._log.info(text)
        else:
            self._log.debug(text)

    def _run(self) -> None:
        device = self.device
        period = 1.0 / self.poll_rate if self.poll_rate > 0 else 0.0
        next_cycle = time.monotonic()
        while not self._stop.is_set():
            if not device.enabled:
                if not self._bring_up():
                    self._stop.wait(self.recovery_period)
                    continue
                next_cycle = time.monotonic()
            with self._lock:
                setpoint = self._setpoint_ma
            try:
                sample = device.cycle(setpoint)
                self._slowest_cycle = max(self._slowest_cycle, device.last_cycle_duration)
            except Epos2Error:
                self.failures += 1
                self._log.error(f'EPOS2 {self.port}: {device.fault}; current zeroed, recovering')
                self._cause = device.fault
                self._set_fault(f'EPOS2 {self.port}: {device.fault}')
                self._stop.wait(self.recovery_period)
                continue
            self._on_feedback(
                MotorFeedback(
                    sample.position_counts,
                    sample.velocity_rpm,
                    sample.current_ma,
                    sample.statusword,
                    None,
                )
            )
            now = time.monotonic()
            if now >= self._next_report:
                self._report(now)
            if period:
                next_cycle += period
                delay = next_cycle - time.monotonic()
                if delay > 0:
                    self._stop.wait(delay)
                else:
                    next_cycle = time.monotonic()  # behind: do not burst to catch up
