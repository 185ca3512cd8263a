"""Host side of the brake servo link: the Arduino's line protocol over pyserial.

The grammar is ``robbit_protocols.servo_line`` (docs/hardware.md, "Servo line protocol").
Opening the port toggles DTR, which resets an Uno, so :meth:`ServoClient.open` waits for the
READY banner (not a fixed sleep); a board that does not reset is found with a ping.  A reply
that does not match the outstanding ``seq`` is dropped (a late answer to an earlier try);
a timeout, an ``ERR -`` (the line was damaged) or a READY (the board rebooted and lost the
command) retries with a new ``seq``.  ``ERR <seq> ...`` is the Arduino refusing a command it
read correctly: raised, not retried.
"""

from __future__ import annotations

from dataclasses import dataclass
import time

from robbit_control.serial_port import PORT_ERRORS, SerialPortOwner
from robbit_protocols.servo_line import SEQ_MODULO, Err, Ok, Ready, format_command, parse_reply


class ServoLinkError(Exception):
    """Base of the servo link errors; ``str()`` is meant for a fault field."""


class ServoTimeoutError(ServoLinkError):
    """No valid reply (or no READY) within the timeout, after the retries."""


class ServoNackError(ServoLinkError):
    """The Arduino answered ``ERR <seq> <code>`` to a command it read."""

    def __init__(self, message: str, code: str) -> None:
        super().__init__(message)
        self.code = code


class ServoPortError(ServoLinkError):
    """The port cannot be opened or was lost: ``open()`` again."""


@dataclass(frozen=True)
class ServoReply:
    seq: int
    state: str  # E, R or U
    pulse_us: int  # pulse the Arduino now commands
    t_ms: int  # Arduino millis() when it acted
    rtt: float  # host round-trip time of this command [s]


@dataclass
class ServoLinkStats:
    commands: int = 0
    retries: int = 0
    timeouts: int = 0
    stale_replies: int = 0
    garbage_lines: int = 0
    damaged_commands: int = 0
    resets: int = 0


class ServoClient(SerialPortOwner):
    """The Arduino brake servo over a serial port (``port``, ``baud``, ``serial_factory``: see
    :class:`SerialPortOwner`).

    ``reply_timeout`` per command try [s]; ``retries`` extra tries; ``ready_timeout`` for the
    boot banner after the open-reset [s] (an Uno with Optiboot takes about 0.5 s).
    """

    def __init__(
        self,
        port: str,
        baud: int = 115200,
        reply_timeout: float = 0.1,
        retries: int = 2,
        ready_timeout: float = 3.0,
        poll: float = 0.005,
        serial_factory=None,
    ) -> None:
        super().__init__(port, baud, serial_factory)
        self.reply_timeout = reply_timeout
        self.retries = retries
        self.ready_timeout = ready_timeout
        self.poll = poll
        self.ready: Ready | None = None
        self.last_reply: ServoReply | None = None
        self.stats = ServoLinkStats()
        self._buffer = bytearray()
        self._seq = 0

    # ------------------------------------------------------------------ port
    def open(self) -> Ready | None:
        """Open the port, wait for READY (the DTR reset); else probe with a ping.

        Returns the banner, or None for a board that did not reset but answers pings.
        """
        self.close()
        self._serial = self._open_port(
            ServoPortError, 'servo', timeout=self.poll, write_timeout=1.0
        )
        self._buffer.clear()
        self.ready = None
        deadline = time.monotonic() + self.ready_timeout
        while time.monotonic() < deadline:
            line = self._read_line(deadline)
            if line is None:
                break
            reply = parse_reply(line)
            if isinstance(reply, Ready):
                self.ready = reply
                return reply
            self.stats.garbage_lines += 1  # boot noise, a bootloader byte, a stale reply
        try:
            self.ping()
        except ServoLinkError as exc:
            raise ServoTimeoutError(
                f'servo link {self.port}: no READY within {self.ready_timeout:.1f} s '
                f'and no answer to a ping ({exc})'
            ) from exc
        return None

    # ------------------------------------------------------------------ commands
    def set_brake(self, engage: bool) -> ServoReply:
        """Engage (True) or release the brake with the sketch's calibrated pulse widths."""
        return self.command('B', 1 if engage else 0)

    def set_pulse(self, pulse_us: int) -> ServoReply:
        """Command a raw pulse width [us] (the Arduino clamps it to its range)."""
        return self.command('W', int(pulse_us))

    def ping(self) -> ServoReply:
        return self.command('P')

    def query(self) -> ServoReply:
        return self.command('Q')

    def command(self, verb: str, *args: int) -> ServoReply:
        """Send one command and return its OK reply; retried as in the module docstring."""
        if self._serial is None:
            raise ServoPortError(f'servo port {self.port} is not open')
        last = ''
        try:
            self._drain()
        except PORT_ERRORS as exc:
            self.close()
            raise ServoPortError(f'servo port {self.port} lost: {exc}') from exc
        for attempt in range(1 + self.retries):
            if attempt:
                self.stats.retries += 1
            seq = self._next_seq()
            start = time.perf_counter()
            try:
                self._serial.write(format_command(verb, seq, *args))
                outcome = self._await_reply(seq, start)
            except PORT_ERRORS as exc:
                self.close()
                raise ServoPortError(f'servo port {self.port} lost: {exc}') from exc
            if isinstance(outcome, ServoReply):
                self.stats.commands += 1
                self.last_reply = outcome
                return outcome
            last = outcome
        raise ServoTimeoutError(
            f'servo command {verb} failed after {1 + self.retries} tries: {last}'
        )

    def _drain(self) -> None:
        """Handle lines that arrived between commands (a READY after a reboot, late replies)."""
        waiting = self._serial.in_waiting
        if waiting:
            self._buffer += self._serial.read(waiting)
        while (end := self._buffer.find(b'\n')) >= 0:
            line = bytes(self._buffer[:end]).decode('ascii', 'replace').strip()
            del self._buffer[: end + 1]
            reply = parse_reply(line)
            if isinstance(reply, Ready):
                self.stats.resets += 1
                self.ready = reply
            elif reply is None:
                self.stats.garbage_lines += 1
            else:
                self.stats.stale_replies += 1

    def _next_seq(self) -> int:
        self._seq = (self._seq + 1) % SEQ_MODULO
        return self._seq

    def _await_reply(self, seq: int, start: float) -> ServoReply | str:
        """The reply to ``seq``, or a string saying why this try failed (retry)."""
        deadline = time.monotonic() + self.reply_timeout
        while True:
            line = self._read_line(deadline)
            if line is None:
                self.stats.timeouts += 1
                return f'no reply within {self.reply_timeout * 1e3:.0f} ms'
            reply = parse_reply(line)
            if isinstance(reply, Ok) and reply.seq == seq:
                return ServoReply(
                    seq, reply.state, reply.pulse_us, reply.t_ms, time.perf_counter() - start
                )
            if isinstance(reply, Err) and reply.seq == seq:
                raise ServoNackError(
                    f'Arduino refused command seq {seq}: {reply.code}', reply.code
                )
            if isinstance(reply, Err) and reply.seq is None:
                self.stats.damaged_commands += 1
                return f'command line damaged ({reply.code})'
            if isinstance(reply, Ready):
                self.stats.resets += 1
                self.ready = reply
                return 'the Arduino rebooted (READY) and lost the command'
            if reply is None:
                self.stats.garbage_lines += 1
            else:
                self.stats.stale_replies += 1

    def _read_line(self, deadline: float) -> str | None:
        ser = self._serial
        while True:
            end = self._buffer.find(b'\n')
            if end >= 0:
                raw = bytes(self._buffer[:end])
                del self._buffer[: end + 1]
                return raw.decode('ascii', 'replace').strip()
            if time.monotonic() >= deadline:
                return None
            chunk = ser.read(max(1, ser.in_waiting))
            if chunk:
                self._buffer += chunk
