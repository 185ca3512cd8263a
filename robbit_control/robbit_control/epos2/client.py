"""Host side of the EPOS2 serial link (pyserial): ReadObject / WriteObject with timeouts and
retries, over the V1 RS232 handshake or the V2 USB framing (docs/hardware.md).

One transaction at a time under a lock.  Link-level failures (timeout, 'F', bad CRC, a
stray byte) are retried up to ``retries`` times; an abort code from the device is not (it
would answer the same again) and a lost port is not (it needs :meth:`Epos2Client.reopen`).
After a timeout the client waits ``resync_delay`` before retrying, so that a device left
half-way through a frame has reset it (the EPOS2 drops a partial frame after its RS232
frame timeout, object 0x2005, 500 ms by default).
"""

from __future__ import annotations

from collections import deque
import contextlib
from dataclasses import dataclass, field
import threading
import time

from robbit_control.serial_port import PORT_ERRORS, SerialPortOwner
from robbit_protocols.epos2 import framing
from robbit_protocols.epos2.framing import ANSWER_OPCODE, FRAMING_V1, FRAMING_V2, NEG_ACK, OK_ACK
from robbit_protocols.epos2.objects import ObjectDef, abort_text, decode, encode

_O = bytes((OK_ACK,))
_F = bytes((NEG_ACK,))


class Epos2Error(Exception):
    """Base of every EPOS2 link and device error; ``str()`` is meant for MotorState.fault."""


class Epos2TimeoutError(Epos2Error):
    """No answer byte within the timeout."""


class Epos2NackError(Epos2Error):
    """The EPOS2 answered 'F': ``stage`` 'ready' (busy) or 'end' (it saw a bad CRC)."""

    def __init__(self, message: str, stage: str) -> None:
        super().__init__(message)
        self.stage = stage


class Epos2CrcError(Epos2Error):
    """The answer frame from the EPOS2 failed the CRC check (the host replied 'F')."""


class Epos2ProtocolError(Epos2Error):
    """An unexpected byte or frame shape (lost sync)."""


class Epos2DeviceError(Epos2Error):
    """The EPOS2 executed the command and returned an abort code."""

    def __init__(self, message: str, code: int) -> None:
        super().__init__(message)
        self.code = code


class Epos2LinkError(Epos2Error):
    """The port is closed or gone (unplugged adapter, closed pty): reopen it."""


RETRIED = (Epos2TimeoutError, Epos2NackError, Epos2CrcError, Epos2ProtocolError)


@dataclass
class LinkStats:
    transactions: int = 0
    retries: int = 0
    timeouts: int = 0
    nacks: int = 0
    crc_errors: int = 0
    protocol_errors: int = 0
    device_errors: int = 0
    failures: int = 0
    latencies: deque = field(default_factory=lambda: deque(maxlen=10000))  # seconds, ok only


class Epos2Client(SerialPortOwner):
    """ReadObject / WriteObject over a serial port.

    ``port``, ``baud``, ``serial_factory``: see :class:`SerialPortOwner`.
    ``timeout`` bounds every wait for a byte or for the rest of a frame [s]; ``retries`` is
    the number of extra attempts per transaction.
    """

    def __init__(
        self,
        port: str,
        baud: int = 115200,
        node_id: int = 1,
        framing_name: str = FRAMING_V1,
        timeout: float = 0.5,
        retries: int = 3,
        resync_delay: float = 0.5,
        busy_delay: float = 0.002,
        serial_factory=None,
    ) -> None:
        if framing_name not in framing.FRAMINGS:
            raise ValueError(f'framing must be one of {framing.FRAMINGS}, not {framing_name!r}')
        super().__init__(port, baud, serial_factory)
        self.node_id = node_id
        self.framing = framing_name
        self.timeout = timeout
        self.retries = retries
        self.resync_delay = resync_delay
        self.busy_delay = busy_delay
        self.stats = LinkStats()
        self.last_latency = 0.0
        self._lock = threading.RLock()

    # ------------------------------------------------------------------ port
    def open(self) -> None:
        with self._lock:
            if self._serial is not None:
                return
            ser = self._open_port(
                Epos2LinkError, 'EPOS2', timeout=self.timeout, write_timeout=self.timeout
            )
            # real ttyS/ttyUSB only; a pty refuses with ValueError (docs/hardware.md)
            with contextlib.suppress(ValueError, OSError, AttributeError, NotImplementedError):
                ser.set_low_latency_mode(True)
            self._serial = ser

    def close(self) -> None:
        with self._lock:
            super().close()

    def reopen(self) -> None:
        with self._lock:
            self.close()
            self.open()

    # ------------------------------------------------------------------ objects
    def read_object(self, obj: ObjectDef, retries: int | None = None) -> int:
        """Value of ``obj``, masked to its size and sign-extended."""
        return decode(obj, self.read_raw(obj.index, obj.subindex, obj.label(), retries))

    def write_object(self, obj: ObjectDef, value: int, retries: int | None = None) -> None:
        self.write_raw(obj.index, obj.subindex, encode(obj, int(value)), obj.label(), retries)

    def read_raw(
        self, index: int, subindex: int, label: str = '', retries: int | None = None
    ) -> bytes:
        """The 4 data bytes of ReadObject ``index/subindex``."""
        what = f'ReadObject {label or f"0x{index:04X}/{subindex:02X}"}'
        payload = framing.read_request(index, subindex, self.node_id)
        answer = self.transaction(framing.OP_READ_OBJECT, payload, what, retries, 8)
        return self._check_answer(answer, what)

    def write_raw(
        self, index: int, subindex: int, value: bytes, label: str = '', retries: int | None = None
    ) -> None:
        what = f'WriteObject {label or f"0x{index:04X}/{subindex:02X}"}'
        payload = framing.write_request(index, subindex, self.node_id, value)
        answer = self.transaction(framing.OP_WRITE_OBJECT, payload, what, retries, 4)
        self._check_answer(answer, what)

    def _check_answer(self, answer: bytes, what: str) -> bytes:
        code, value = framing.parse_answer(answer)
        if code:
            self.stats.device_errors += 1
            raise Epos2DeviceError(f'EPOS2 {what}: abort code {abort_text(code)}', code)
        return value

    # ------------------------------------------------------------------ transactions
    def transaction(
        self,
        opcode: int,
        payload: bytes,
        what: str = '',
        retries: int | None = None,
        answer_bytes: int | None = None,
    ) -> bytes:
        """Send one command, return the answer's data bytes; retried on link-level errors."""
        what = what or f'opcode 0x{opcode:02X}'
        attempts = 1 + (self.retries if retries is None else retries)
        with self._lock:
            last: Epos2Error | None = None
            for attempt in range(attempts):
                if attempt:
                    self.stats.retries += 1
                    if isinstance(last, Epos2TimeoutError):
                        time.sleep(self.resync_delay)
                    elif isinstance(last, Epos2NackError) and last.stage == 'ready':
                        time.sleep(self.busy_delay)
                start = time.perf_counter()
                try:
                    answer = self._once(opcode, payload)
                    if answer_bytes is not None and len(answer) != answer_bytes:
                        raise Epos2ProtocolError(
                            f'answer of {len(answer)} data bytes, {answer_bytes} expected'
                        )
                except RETRIED as exc:
                    self._count(exc)
                    last = exc
                    continue
                self.last_latency = time.perf_counter() - start
                self.stats.transactions += 1
                self.stats.latencies.append(self.last_latency)
                return answer
            self.stats.failures += 1
            prefix = f'EPOS2 {what} failed after {attempts} attempts: '
            raise type(last)(*_args(last, prefix)) from last

    def _count(self, exc: Epos2Error) -> None:
        if isinstance(exc, Epos2TimeoutError):
            self.stats.timeouts += 1
        elif isinstance(exc, Epos2NackError):
            self.stats.nacks += 1
        elif isinstance(exc, Epos2CrcError):
            self.stats.crc_errors += 1
        else:
            self.stats.protocol_errors += 1

    def _once(self, opcode: int, payload: bytes) -> bytes:
        ser = self._serial
        if ser is None:
            raise Epos2LinkError(f'EPOS2 port {self.port} is not open')
        try:
            ser.reset_input_buffer()  # drop late bytes of an earlier, failed transaction
            if self.framing == FRAMING_V2:
                return self._once_v2(ser, opcode, payload)
            return self._once_v1(ser, opcode, payload)
        except PORT_ERRORS as exc:
            self.close()
            raise Epos2LinkError(f'EPOS2 port {self.port} lost: {exc}') from exc

    def _read(self, ser, count: int, waiting_for: str) -> bytes:
        data = ser.read(count)
        if len(data) < count:
            raise Epos2TimeoutError(
                f'no {waiting_for} within {self.timeout * 1e3:.0f} ms '
                f'({len(data)} of {count} bytes)'
            )
        return data

    def _once_v1(self, ser, opcode: int, payload: bytes) -> bytes:
        frame = framing.encode_v1(opcode, payload)
        ser.write(frame[:1])
        self._expect_ack(self._read(ser, 1, 'ready ack'), 'ready')
        ser.write(frame[1:])
        self._expect_ack(self._read(ser, 1, 'end ack'), 'end')
        answer_op = self._read(ser, 1, 'answer')[0]
        if answer_op != ANSWER_OPCODE:
            raise Epos2ProtocolError(f'answer opcode 0x{answer_op:02X}, 0x00 expected')
        ser.write(_O)
        length = self._read(ser, 1, 'answer length')
        body = self._read(ser, framing.v1_body_length(length[0]), 'answer body')
        try:
            data = framing.decode_v1(ANSWER_OPCODE, length + body)
        except framing.FrameError as exc:
            ser.write(_F)
            raise Epos2CrcError(f'answer frame rejected: {exc}') from exc
        ser.write(_O)
        return data

    @staticmethod
    def _expect_ack(byte: bytes, stage: str) -> None:
        if byte == _O:
            return
        if byte == _F:
            meaning = 'not ready (busy)' if stage == 'ready' else 'CRC error at the EPOS2'
            raise Epos2NackError(f"'F' as {stage} ack: {meaning}", stage)
        raise Epos2ProtocolError(f'byte 0x{byte[0]:02X} instead of the {stage} ack')

    def _once_v2(self, ser, opcode: int, payload: bytes) -> bytes:
        ser.write(framing.encode_v2(opcode, payload))
        decoder = framing.V2Decoder()
        deadline = time.monotonic() + self.timeout
        while True:
            chunk = ser.read(max(1, ser.in_waiting))
            for item in decoder.feed(chunk):
                if isinstance(item, framing.FrameCrcError):
                    raise Epos2CrcError(f'answer frame rejected: {item}')
                if isinstance(item, framing.FrameError):
                    raise Epos2ProtocolError(str(item))
                if item.opcode != ANSWER_OPCODE:
                    raise Epos2ProtocolError(f'answer opcode 0x{item.opcode:02X}')
                return item.data
            if not chunk or time.monotonic() > deadline:
                raise Epos2TimeoutError(
                    f'no complete V2 answer within {self.timeout * 1e3:.0f} ms'
                )


def _args(exc: Epos2Error, prefix: str) -> tuple:
    message = prefix + str(exc)
    if isinstance(exc, Epos2NackError):
        return message, exc.stage
    return (message,)
