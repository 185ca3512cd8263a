"""brake_trigger ``servo_link: serial``: the brake servo through the Arduino line protocol.

:class:`SerialServoLink` wraps :class:`robbit_control.servo_client.ServoClient` (docs/hardware.md,
"Servo line protocol") in a worker thread so that :meth:`command`, called from the encoder
callback, never blocks: it puts the pulse width in a one-slot mailbox (the latest command
wins; an older one not yet sent is dropped, it would be superseded at once) and returns.

The worker opens ``servo_port`` (the Uno resets on open: it waits for ``READY``), sends the
released pulse width (the safe state), then sends each new command as ``W <seq> <us>`` with
the node's ``servo_engage_us`` / ``servo_release_us`` and logs the round-trip time. A lost
port or a command that failed after its retries is logged as an error and the port is
reopened after ``servo_reopen_period`` s; the last wanted width is sent again once it is back.
"""

from __future__ import annotations

import threading

from rclpy.node import Node

from robbit_common.params import declare
from robbit_control.serial_port import prefer_io_threads
from robbit_control.servo_client import ServoClient, ServoLinkError, ServoNackError
from robbit_protocols.servo_line import checked_pulse_widths


def declare_parameters(node: Node) -> dict:
    """Declare the link's parameters (read-only, with descriptors); returns the values."""
    return {
        'port': declare(
            node,
            'servo_port',
            '/dev/ttyACM0',
            'serial port of the brake Arduino (prefer /dev/serial/by-id/...)',
            read_only=True,
        ),
        'baud': declare(
            node,
            'servo_baud',
            115200,
            'brake Arduino baud rate [bit/s]',
            low=1200,
            high=2_000_000,
            read_only=True,
        ),
        'reply_timeout': declare(
            node,
            'servo_reply_timeout',
            0.1,
            'wait for the reply to one servo command try [s, wall clock]',
            low=0.001,
            high=10.0,
            read_only=True,
        ),
        'retries': declare(
            node,
            'servo_retries',
            2,
            'extra tries of a servo command (new sequence number each)',
            low=0,
            high=20,
            read_only=True,
        ),
        'ready_timeout': declare(
            node,
            'servo_ready_timeout',
            3.0,
            'wait for READY after opening the port (the Uno resets) [s, wall clock]',
            low=0.01,
            high=30.0,
            read_only=True,
        ),
        'reopen_period': declare(
            node,
            'servo_reopen_period',
            1.0,
            'after a port or command error: reopen the port after this long [s, wall clock]',
            low=0.01,
            high=60.0,
            read_only=True,
        ),
    }


class SerialServoLink:
    """ServoLink (seams.py protocol) over the Arduino serial line protocol, non-blocking."""

    def __init__(
        self,
        node: Node,
        engage_us: int,
        release_us: int,
        link: ServoClient | None = None,
        **options,
    ) -> None:
        self._log = node.get_logger()
        values = declare_parameters(node)
        values.update(options)
        self.port = values['port']
        self.reopen_period = float(values['reopen_period'])
        self.set_pulse_widths(engage_us, release_us)
        self.link = link or ServoClient(
            values['port'],
            baud=int(values['baud']),
            reply_timeout=float(values['reply_timeout']),
            retries=int(values['retries']),
            ready_timeout=float(values['ready_timeout']),
        )
        self._cond = threading.Condition()
        self._wanted = self.release_us  # the safe state first
        self._pending = True
        self._closing = False
        self.ready = threading.Event()  # set once the port is open and the safe state is sent
        self.fault = f'servo {self.port}: not open yet'
        self.sent = 0
        self.superseded = 0
        self.errors = 0
        self.last_rtt = 0.0
        self.max_rtt = 0.0
        prefer_io_threads()
        self._thread = threading.Thread(target=self._run, name='servo-link', daemon=True)
        self._thread.start()

    # ------------------------------------------------------------------ ServoLink protocol
    def set_pulse_widths(self, engage_us: int, release_us: int) -> None:
        self.engage_us, self.release_us = checked_pulse_widths(engage_us, release_us)

    def command(self, engage: bool, stamp=None) -> None:
        """Queue the engage/release width; returns at once (the latest command wins)."""
        with self._cond:
            if self._pending:
                self.superseded += 1
            self._wanted = self.engage_us if engage else self.release_us
            self._pending = True
            self._cond.notify()

    def close(self, timeout: float = 0.5) -> None:
        """Send a command still queued (up to ``timeout`` s), stop the worker, close the port."""
        with self._cond:
            self._closing = True
            self._cond.notify()
        self._thread.join(timeout + self.link.reply_timeout * (1 + self.link.retries))
        self.link.close()

    # ------------------------------------------------------------------ worker
    def _open(self) -> bool:
        try:
            ready = self.link.open()
        except ServoLinkError as exc:
            self._error(f'servo {self.port}: {exc}')
            return False
        self._log.info(
            f'servo {self.port}: '
            + (
                f'READY {ready.version} (pulse {ready.pulse_min}-{ready.pulse_max} us)'
                if ready
                else 'no READY, but the board answers pings'
            )
        )
        with self._cond:
            self._pending = True  # (re)send the width wanted now, the safe one at start
        return True

    def _error(self, text: str) -> None:
        self.errors += 1
        self.fault = text
        self._log.error(f'{text}; retrying in {self.reopen_period:g} s')

    def _run(self) -> None:
        while True:
            with self._cond:
                if self._closing and not (self._pending and self.link.is_open):
                    return
            if not self.link.is_open and not self._open():
                with self._cond:
                    self._cond.wait_for(lambda: self._closing, self.reopen_period)
                continue
            with self._cond:
                self._cond.wait_for(lambda: self._pending or self._closing)
                if not self._pending:
                    continue
                pulse, self._pending = self._wanted, False
            try:
                reply = self.link.set_pulse(pulse)
            except ServoNackError as exc:
                self._error(f'servo {self.port}: W {pulse} refused: {exc}')
                continue
            except ServoLinkError as exc:
                self.link.close()
                with self._cond:
                    if not self._pending:  # resend this one once the port is back
                        self._wanted, self._pending = pulse, True
                self._error(f'servo {self.port}: W {pulse} failed: {exc}')
                with self._cond:
                    self._cond.wait_for(lambda: self._closing, self.reopen_period)
                continue
            self.sent += 1
            self.last_rtt = reply.rtt
            self.max_rtt = max(self.max_rtt, reply.rtt)
            self.fault = ''
            if not self.ready.is_set():
                self.ready.set()
            self._log.info(
                f'servo W {pulse} us: OK {reply.state} in {reply.rtt * 1e3:.2f} ms '
                f'(max {self.max_rtt * 1e3:.2f} ms, {self.sent} sent, '
                f'{self.link.stats.retries} retries)',
                throttle_duration_sec=1.0,
            )
