"""EPOS2 emulator: the maxon serial protocol, the object dictionary and the CiA 402 drive.

Research hardware_protocols.md §1.13.  Three layers, the first two pure:

* :class:`Epos2Drive` - object dictionary with maxon's abort codes, CiA 402 state machine
  driven by controlword writes, current mode.  It owns no dynamics: ``on_current_setpoint``
  receives the effective current command [mA] (clamped to 0x6410/02, zero unless operation
  enabled in current mode) and ``feedback()`` supplies ``(position_counts, velocity_rpm,
  current_ma)``; the ROS node wires these to hw/motor/command and hw/motor/feedback.
* :class:`Epos2Core` - the V1 byte state machine (or V2 frames), bytes in / bytes out with
  the time passed in, with fault injection: ``crc_error``, ``f_reply``, ``drop_bytes``,
  ``delay``.
* :class:`Epos2Emulator` - the core on a pseudo-terminal in a thread (``port`` is the slave
  path), plus ``disconnect`` / ``reconnect``.

Framing and CRC are the driver's own code (``robbit_protocols.epos2``), so driver and emulator
cannot drift apart silently; the test frames (``robbit_protocols.epos2.vectors``) check both.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
import time

from robbit_protocols.epos2 import framing
from robbit_protocols.epos2 import objects as od
from robbit_protocols.epos2.framing import ANSWER_OPCODE, NEG_ACK, OK_ACK

from .pty_server import PtyDevice, PtyServer
from .scheduler import Scheduler

_O = bytes((OK_ACK,))
_F = bytes((NEG_ACK,))

# Modes of operation an EPOS2 accepts (maxon Definitions.h OMD_*): PPM, PVM, HMM, IPM, and the
# maxon-specific position, velocity, current, master encoder, step/direction modes.
_MODES = {1, 3, 6, 7, -1, -2, -3, -5, -6}

_INITIAL_VALUES = {
    od.CONTINUOUS_CURRENT_LIMIT: 5000,  # [U] EPOS2 24/5 rating
    od.OUTPUT_CURRENT_LIMIT: 10000,  # [U]
    od.POLE_PAIR_NUMBER: 7,  # EC 60 flat (docs/hardware.md)
    od.MAX_SPEED_CURRENT_MODE: 5000,  # [U]
    od.MOTOR_TYPE: 10,  # EC sinusoidal [U]
    od.SENSOR_TYPE: 1,  # [U]
    od.ENCODER_PULSE_NUMBER: 500,  # [U]
    od.RS232_FRAME_TIMEOUT: 500,
    od.RS232_BAUD_RATE: 7,  # encoding [U]
}


class SimpleMotor:
    """Stand-in physics when no ``feedback`` hook is given: a free flywheel on the motor.

    d(rpm)/dt = ``rpm_per_s_per_a`` · i; position in counts at ``counts_per_rev``.
    """

    def __init__(
        self,
        rpm_per_s_per_a: float = 2000.0,
        counts_per_rev: int = 2000,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.rpm_per_s_per_a = rpm_per_s_per_a
        self.counts_per_rev = counts_per_rev
        self.clock = clock
        self.current_ma = 0
        self.rpm = 0.0
        self.counts = 0.0
        self._t = clock()

    def _advance(self) -> None:
        now = self.clock()
        dt, self._t = now - self._t, now
        rpm0 = self.rpm
        self.rpm += self.rpm_per_s_per_a * self.current_ma / 1000.0 * dt
        self.counts += 0.5 * (rpm0 + self.rpm) / 60.0 * self.counts_per_rev * dt

    def set_current(self, current_ma: int) -> None:
        self._advance()
        self.current_ma = current_ma

    def feedback(self) -> tuple[int, int, int]:
        self._advance()
        return round(self.counts), round(self.rpm), self.current_ma


class Epos2Drive:
    """Object dictionary + CiA 402 state machine + current mode (no dynamics)."""

    def __init__(
        self,
        on_current_setpoint: Callable[[int], None] | None = None,
        feedback: Callable[[], tuple[int, int, int]] | None = None,
    ) -> None:
        if feedback is None:
            motor = SimpleMotor()
            feedback = motor.feedback
            if on_current_setpoint is None:
                on_current_setpoint = motor.set_current
        self.on_current_setpoint = on_current_setpoint
        self.feedback = feedback
        self.state = od.SWITCH_ON_DISABLED
        self.values: dict[tuple[int, int], int] = {obj.key: 0 for obj in od.OBJECTS}
        for obj, value in _INITIAL_VALUES.items():
            self.values[obj.key] = value
        self._indices = {obj.index for obj in od.OBJECTS}
        self.effective_current_ma = 0
        self.fault_reason = ''

    # ------------------------------------------------------------------ state
    @property
    def statusword(self) -> int:
        return od.STATUSWORDS[self.state]

    @property
    def mode(self) -> int:
        return self.values[od.MODES_OF_OPERATION.key]

    def trip_fault(self, reason: str = 'injected') -> None:
        """Enter the fault state (statusword 0x0108), e.g. an over-current trip."""
        self.state = od.FAULT
        self.fault_reason = reason
        self._update_current()

    def _controlword(self, cw: int, previous: int) -> None:
        state = self.state
        if state == od.FAULT:
            if cw & 0x80 and not previous & 0x80:
                self.state, self.fault_reason = od.SWITCH_ON_DISABLED, ''
            return
        if cw & 0x80:
            return  # fault reset bit outside the fault state: no transition
        if cw & 0x02 == 0:  # disable voltage
            self.state = od.SWITCH_ON_DISABLED
        elif cw & 0x04 == 0:  # quick stop
            self.state = (
                od.QUICK_STOP_ACTIVE if state == od.OPERATION_ENABLED else od.SWITCH_ON_DISABLED
            )
        elif cw & 0x0F == 0x06:  # shutdown
            if state in (od.SWITCH_ON_DISABLED, od.SWITCHED_ON, od.OPERATION_ENABLED):
                self.state = od.READY_TO_SWITCH_ON
        elif cw & 0x0F == 0x07:  # switch on / disable operation
            if state in (od.READY_TO_SWITCH_ON, od.OPERATION_ENABLED):
                self.state = od.SWITCHED_ON
        elif cw & 0x0F == 0x0F and state in (
            od.READY_TO_SWITCH_ON,
            od.SWITCHED_ON,
            od.QUICK_STOP_ACTIVE,
        ):
            self.state = od.OPERATION_ENABLED  # maxon also goes 0x0006 -> 0x000F directly

    def _update_current(self) -> None:
        if self.state == od.OPERATION_ENABLED and self.mode == od.MODE_CURRENT:
            limit = self.values[od.OUTPUT_CURRENT_LIMIT.key]
            command = self.values[od.CURRENT_SETTING_VALUE.key]
            current = max(-limit, min(limit, command))
        else:
            current = 0
        self.effective_current_ma = current
        if self.on_current_setpoint is not None:
            self.on_current_setpoint(current)

    # ------------------------------------------------------------------ objects
    def _lookup(self, index: int, subindex: int) -> tuple[od.ObjectDef | None, int]:
        obj = od.BY_KEY.get((index, subindex))
        if obj is not None:
            return obj, od.ERR_NONE
        if index in self._indices:
            return None, od.ERR_SUBINDEX_DOES_NOT_EXIST
        return None, od.ERR_OBJECT_DOES_NOT_EXIST

    def read(self, index: int, subindex: int) -> tuple[int, bytes]:
        """(abort code, 4 data bytes) of ReadObject; short objects zero-padded."""
        obj, code = self._lookup(index, subindex)
        if obj is None:
            return code, bytes(4)
        if obj.access == 'wo':
            return od.ERR_WRITE_ONLY, bytes(4)
        return od.ERR_NONE, od.encode(obj, self._value(obj))

    def _value(self, obj: od.ObjectDef) -> int:
        if obj is od.STATUSWORD:
            return self.statusword
        if obj is od.MODES_OF_OPERATION_DISPLAY:
            return self.mode
        if obj in (
            od.POSITION_ACTUAL_VALUE,
            od.VELOCITY_ACTUAL_VALUE,
            od.VELOCITY_ACTUAL_AVERAGED,
            od.CURRENT_ACTUAL_VALUE,
            od.CURRENT_ACTUAL_AVERAGED,
            od.CURRENT_DEMAND_VALUE,
        ):
            position, velocity, current = self.feedback()
            if obj is od.POSITION_ACTUAL_VALUE:
                return _wrap(int(position), obj)
            if obj in (od.VELOCITY_ACTUAL_VALUE, od.VELOCITY_ACTUAL_AVERAGED):
                return _clip(int(velocity), obj)
            if obj is od.CURRENT_DEMAND_VALUE:
                return self.effective_current_ma
            return _clip(int(current), obj)
        return self.values[obj.key]

    def write(self, index: int, subindex: int, data: bytes) -> int:
        """Abort code of WriteObject; ``data`` the data bytes the frame carried (4 in the
        protocol's 4-word frame, 2 in a 3-word one: enough for a 1- or 2-byte object, whose
        missing upper bytes are the zeros maxon's own library sends)."""
        obj, code = self._lookup(index, subindex)
        if obj is None:
            return code
        if obj.access == 'ro':
            return od.ERR_READ_ONLY
        if len(data) < obj.size:
            return od.ERR_LENGTH_TOO_LOW  # a 3-word write to a 4-byte object
        data = bytes(data).ljust(4, b'\x00')
        value = od.decode(obj, data)
        if obj.size < 4 and any(data[obj.size : 4]):
            # upper bytes set: the value does not fit the object's type
            return od.ERR_VALUE_TOO_HIGH
        if obj is od.MODES_OF_OPERATION and value not in _MODES:
            return od.ERR_VALUE_RANGE
        previous = self.values[obj.key]
        self.values[obj.key] = value
        if obj is od.CONTROLWORD:
            self._controlword(value, previous)
            self._update_current()
        elif obj in (od.CURRENT_SETTING_VALUE, od.MODES_OF_OPERATION, od.OUTPUT_CURRENT_LIMIT):
            self._update_current()
        return od.ERR_NONE


def _wrap(value: int, obj: od.ObjectDef) -> int:
    low, high = obj.limits
    span = high - low + 1
    return (value - low) % span + low


def _clip(value: int, obj: od.ObjectDef) -> int:
    low, high = obj.limits
    return max(low, min(high, value))


# ---------------------------------------------------------------------------- byte core

IDLE, LEN, BODY, WAIT_HOST_READY, WAIT_HOST_END = (
    'idle',
    'len',
    'body',
    'wait_host_ready',
    'wait_host_end',
)


@dataclass
class Epos2CoreStats:
    frames_ok: int = 0  # answer acknowledged by the host
    rx_crc_errors: int = 0  # host frames with a bad CRC ('F' end ack)
    host_nacks: int = 0  # host answered 'F' to our answer
    frame_timeouts: int = 0  # partial host frame dropped after frame_timeout
    answer_timeouts: int = 0  # host did not acknowledge our answer in time
    resyncs: int = 0  # a new opcode arrived while we waited for an ack
    injected: dict = field(default_factory=dict)


class Epos2Core:
    """The device side of the serial link, pure: see the module docstring.

    ``processing_delay`` [s] between the end ack and the answer (0.5 ms [U], docs/hardware.md);
    ``frame_timeout`` drops a partial host frame (0x2005, 500 ms on an EPOS2); ``ack_timeout``
    bounds the wait for the host's 'O'; ``unknown_opcode`` 'nack' answers 'F' at once,
    'error' takes the frame and answers abort code 0x0F00FFBF (the real EPOS2 is [U]).
    """

    def __init__(
        self,
        drive: Epos2Drive | None = None,
        node_id: int = 1,
        framing_name: str = framing.FRAMING_V1,
        processing_delay: float = 0.0005,
        frame_timeout: float = 0.5,
        ack_timeout: float = 0.5,
        unknown_opcode: str = 'nack',
        baud: int | None = None,
    ) -> None:
        self.drive = drive or Epos2Drive()
        self.node_id = node_id
        self.framing = framing_name
        self.processing_delay = processing_delay
        self.frame_timeout = frame_timeout
        self.ack_timeout = ack_timeout
        self.unknown_opcode = unknown_opcode
        self.out = Scheduler(baud)
        self.stats = Epos2CoreStats()
        self._v2 = framing.V2Decoder()
        self._faults = {
            'crc_error': 0,
            'f_ready': 0,
            'f_end': 0,
            'drop_rx': 0,
            'drop_tx': 0,
            'drop_rx_skip': 0,
            'drop_tx_skip': 0,
            'delay_count': 0,
        }
        self._delay = 0.0
        self._reset(0.0)

    # ------------------------------------------------------------------ fault injection
    def crc_error(self, count: int = 1) -> None:
        """Corrupt the CRC of the next ``count`` answer frames."""
        self._faults['crc_error'] += count

    def f_reply(self, count: int = 1, stage: str = 'end') -> None:
        """Answer 'F' to the next ``count`` frames: stage 'ready' (busy) or 'end' (CRC bad)."""
        if stage not in ('ready', 'end'):
            raise ValueError("stage is 'ready' or 'end'")
        self._faults['f_' + stage] += count

    def drop_bytes(self, count: int = 1, direction: str = 'tx', skip: int = 0) -> None:
        """Lose ``count`` bytes after ``skip`` bytes: 'tx' ours to the host, 'rx' the host's."""
        if direction == 'tx':
            self._faults['drop_tx_skip'] = skip
            self._faults['drop_tx'] += count
        elif direction == 'rx':
            self._faults['drop_rx_skip'] = skip
            self._faults['drop_rx'] += count
        else:
            raise ValueError("direction is 'tx' or 'rx'")

    def delay(self, seconds: float, count: int = 1) -> None:
        """Delay the next ``count`` answers by ``seconds`` (beyond the host timeout: a stall)."""
        self._delay = seconds
        self._faults['delay_count'] += count

    def _take(self, name: str) -> bool:
        if self._faults.get(name, 0) > 0:
            self._faults[name] -= 1
            self.stats.injected[name] = self.stats.injected.get(name, 0) + 1
            return True
        return False

    # ------------------------------------------------------------------ core interface
    def host_opened(self, now: float) -> None:
        pass

    def host_closed(self, now: float) -> None:
        self._reset(now)

    def next_due(self) -> float | None:
        due = self.out.next_due()
        if self._deadline is not None:
            due = self._deadline if due is None else min(due, self._deadline)
        return due

    def transmit(self, now: float) -> bytes:
        self._check_timeouts(now)
        data = self.out.pop_due(now)
        if not data or self._faults['drop_tx'] <= 0:
            return data
        kept = bytearray()
        for byte in data:
            if self._faults['drop_tx_skip'] > 0:
                self._faults['drop_tx_skip'] -= 1
                kept.append(byte)
            elif not self._take('drop_tx'):
                kept.append(byte)
        return bytes(kept)

    def receive(self, data: bytes, now: float) -> None:
        self._check_timeouts(now)
        for byte in data:
            if self._faults['drop_rx'] > 0:
                if self._faults['drop_rx_skip'] > 0:
                    self._faults['drop_rx_skip'] -= 1
                elif self._take('drop_rx'):
                    continue
            if self.framing == framing.FRAMING_V2:
                self._receive_v2(bytes((byte,)), now)
            else:
                self._receive_v1(byte, now)
            self._last_rx = now

    # ------------------------------------------------------------------ V1
    def _reset(self, now: float) -> None:
        self.state = IDLE
        self._opcode = 0
        self._len = 0
        self._body = bytearray()
        self._answer = b''
        self._deadline: float | None = None
        self._last_rx = now
        self._v2.reset()

    def _check_timeouts(self, now: float) -> None:
        if self.state in (LEN, BODY) and now - self._last_rx > self.frame_timeout:
            self.stats.frame_timeouts += 1
            self._reset(now)
        elif self._deadline is not None and now > self._deadline:
            self.stats.answer_timeouts += 1
            self._reset(now)

    def _receive_v1(self, byte: int, now: float) -> None:
        state = self.state
        if state == IDLE:
            self._opcode_byte(byte, now)
        elif state == LEN:
            self._len, self._body, self.state = byte, bytearray(), BODY
        elif state == BODY:
            self._body.append(byte)
            if len(self._body) == framing.v1_body_length(self._len):
                self._frame_complete(now)
        elif state == WAIT_HOST_READY:
            if byte == OK_ACK and self.out.next_due() is None:
                self.out.send(self._answer, now)
                self.state = WAIT_HOST_END
                self._deadline = self._sent_by(now) + self.ack_timeout
            else:
                self._resync(byte, now)
        elif state == WAIT_HOST_END:
            if byte == OK_ACK:
                self.stats.frames_ok += 1
                self._reset(now)
            elif byte == NEG_ACK:
                self.stats.host_nacks += 1
                self._reset(now)
            else:
                self._resync(byte, now)

    def _sent_by(self, now: float) -> float:
        due = self.out.next_due()
        return now if due is None else due

    def _resync(self, byte: int, now: float) -> None:
        self.stats.resyncs += 1
        self.out.clear_bytes()
        self._reset(now)
        self._opcode_byte(byte, now)

    def _opcode_byte(self, byte: int, now: float) -> None:
        if self._take('f_ready'):
            self.out.send(_F, now)
            return
        known = byte in (framing.OP_READ_OBJECT, framing.OP_WRITE_OBJECT)
        if not known and self.unknown_opcode == 'nack':
            self.out.send(_F, now)
            return
        self._opcode, self.state = byte, LEN
        self.out.send(_O, now)

    def _frame_complete(self, now: float) -> None:
        try:
            data = framing.decode_v1(self._opcode, bytes((self._len,)) + bytes(self._body))
        except framing.FrameError:
            self.stats.rx_crc_errors += 1
            self.out.send(_F, now)
            self._reset(now)
            return
        if self._take('f_end'):
            self.out.send(_F, now)
            self._reset(now)
            return
        self.out.send(_O, now)
        answer = self.execute(self._opcode, data)
        frame = framing.encode_v1(ANSWER_OPCODE, answer)
        if self._take('crc_error'):
            frame = frame[:-1] + bytes((frame[-1] ^ 0xFF,))
        self._answer = frame[1:]
        delay = self.processing_delay + (self._delay if self._take('delay_count') else 0.0)
        sent = self.out.send(bytes((ANSWER_OPCODE,)), now + delay)
        self.state = WAIT_HOST_READY
        self._deadline = sent + self.ack_timeout

    # ------------------------------------------------------------------ V2
    def _receive_v2(self, chunk: bytes, now: float) -> None:
        for item in self._v2.feed(chunk):
            if isinstance(item, framing.FrameError):
                self.stats.rx_crc_errors += 1
                continue  # no answer: the host times out and retries
            if self._take('f_end') or self._take('f_ready'):
                continue
            frame = framing.encode_v2(ANSWER_OPCODE, self.execute(item.opcode, item.data))
            if self._take('crc_error'):
                frame = frame[:-1] + bytes((frame[-1] ^ 0x01,))
            delay = self.processing_delay + (self._delay if self._take('delay_count') else 0.0)
            self.out.send(frame, now + delay)
            self.stats.frames_ok += 1

    # ------------------------------------------------------------------ commands
    def execute(self, opcode: int, data: bytes) -> bytes:
        """Answer data of one command (ReadObject / WriteObject; else illegal command)."""
        if opcode == framing.OP_READ_OBJECT:
            if len(data) != 4:
                return framing.read_answer(od.ERR_COMMAND_SPECIFIER)
            index, subindex, node, _ = framing.parse_object_request(data)
            if node not in (0, self.node_id):
                return framing.read_answer(od.ERR_NODE_ID)
            code, value = self.drive.read(index, subindex)
            return framing.read_answer(code, value)
        if opcode == framing.OP_WRITE_OBJECT:
            # The protocol's WriteObject is 4 words (index, subindex + node, 4 data bytes); some
            # open-source EPOS libraries send 3 (2 data bytes) for 1- and 2-byte objects. The
            # frame layer is length-delimited and CRC-checked, so the drive has the words; like
            # an expedited SDO write, it takes them when they hold the object (hardware.md,
            # "Open items": to confirm on the robot). No data word, or more than 4: refused.
            if len(data) <= 4:
                return framing.write_answer(od.ERR_LENGTH_TOO_LOW)
            if len(data) > 8:
                return framing.write_answer(od.ERR_LENGTH_TOO_HIGH)
            index, subindex, node, value = framing.parse_object_request(data)
            if node not in (0, self.node_id):
                return framing.write_answer(od.ERR_NODE_ID)
            return framing.write_answer(self.drive.write(index, subindex, value))
        return framing.write_answer(od.ERR_ILLEGAL_COMMAND)


# ---------------------------------------------------------------------------- pty


class Epos2Emulator(PtyDevice):
    """An emulated EPOS2 on a pseudo-terminal.

    ``Epos2Emulator(on_current_setpoint=f, feedback=g)``: ``f(current_ma: int)`` is called
    (from the emulator thread) with the effective current command whenever it is written or
    changes with the drive state; ``g() -> (position_counts, velocity_rpm, current_ma)`` is
    called whenever the host reads a feedback object.  Without hooks a :class:`SimpleMotor`
    stands in.  ``start()`` returns the path to open (``link`` if given, else ``/dev/pts/N``).
    """

    def __init__(
        self,
        on_current_setpoint: Callable[[int], None] | None = None,
        feedback: Callable[[], tuple[int, int, int]] | None = None,
        link: str | None = None,
        **core_options,
    ) -> None:
        self.drive = Epos2Drive(on_current_setpoint, feedback)
        self.core = Epos2Core(self.drive, **core_options)
        self.server = PtyServer(self.core, link=link, name='epos2-emulator')

    @property
    def statusword(self) -> int:
        with self.server.lock:
            return self.drive.statusword

    @property
    def effective_current_ma(self) -> int:
        with self.server.lock:
            return self.drive.effective_current_ma

    # faults (thread-safe wrappers)
    def crc_error(self, count: int = 1) -> None:
        with self.server.lock:
            self.core.crc_error(count)

    def f_reply(self, count: int = 1, stage: str = 'end') -> None:
        with self.server.lock:
            self.core.f_reply(count, stage)

    def drop_bytes(self, count: int = 1, direction: str = 'tx', skip: int = 0) -> None:
        with self.server.lock:
            self.core.drop_bytes(count, direction, skip)

    def delay(self, seconds: float, count: int = 1) -> None:
        with self.server.lock:
            self.core.delay(seconds, count)

    def trip_fault(self, reason: str = 'injected') -> None:
        with self.server.lock:
            self.drive.trip_fault(reason)
