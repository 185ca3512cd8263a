"""Frame layers of the maxon EPOS2 serial protocols (docs/hardware.md).

V1 "MAXON_RS232" (RS232 connector, also through a USB-RS232 converter)::

    host: OpCode            -> EPOS: 'O' ready ack ('F' = not ready / busy)
    host: Len-1 Data CRC    -> EPOS: 'O' end ack   ('F' = CRC bad, command not executed)
    EPOS: 0x00 (answer)     -> host: 'O'
    EPOS: Len-1 Data CRC    -> host: 'O' (CRC ok) / 'F' (CRC bad)

    Len-1 = number of 16-bit data words minus one; data words low byte first; CRC low byte
    first.  No sync bytes, no stuffing.

V2 "MAXON SERIAL V2" (the EPOS2's own USB port)::

    DLE(0x90) STX(0x02) OpCode Len Data CRC, Len in words (not minus one), every 0x90 after
    STX doubled on the wire, no handshake.

This module only builds and parses bytes; the pyserial handshake is in ``client.py`` and the
device side in ``robbit_sim.emulators.epos2_emulator``, both on top of these functions.
"""

from __future__ import annotations

from dataclasses import dataclass

from .crc import crc_v1, crc_v2

OK_ACK = 0x4F  # 'O'
NEG_ACK = 0x46  # 'F'
ANSWER_OPCODE = 0x00
DLE = 0x90
STX = 0x02

OP_READ_OBJECT = 0x10
OP_WRITE_OBJECT = 0x11

FRAMING_V1 = 'rs232_v1'
FRAMING_V2 = 'usb_v2'
FRAMINGS = (FRAMING_V1, FRAMING_V2)


class FrameError(ValueError):
    """A frame that cannot be parsed (bad CRC, wrong length)."""


class FrameCrcError(FrameError):
    """The CRC of a received frame does not match its contents."""


def _pad(data: bytes) -> bytes:
    return data + b'\x00' if len(data) % 2 else data


# ---------------------------------------------------------------------------- V1 (RS232)


def v1_body_length(len_minus_one: int) -> int:
    """Bytes that follow the Len-1 byte: the data words and the CRC."""
    return 2 * (len_minus_one + 1) + 2


def encode_v1(opcode: int, data: bytes) -> bytes:
    """Whole V1 frame in wire order: OpCode, Len-1, data (padded), CRC_lo, CRC_hi.

    The host sends byte 0, waits for the ready ack, then sends the rest.
    """
    data = _pad(data)
    if not data:
        raise ValueError('a V1 frame carries at least one data word')
    len_minus_one = len(data) // 2 - 1
    crc = crc_v1(opcode, len_minus_one, data)
    return bytes((opcode, len_minus_one)) + data + crc.to_bytes(2, 'little')


def decode_v1(opcode: int, len_and_body: bytes) -> bytes:
    """Check a received V1 frame (everything after the OpCode) and return its data bytes."""
    if not len_and_body:
        raise FrameError('empty V1 frame')
    len_minus_one = len_and_body[0]
    body = len_and_body[1:]
    if len(body) != v1_body_length(len_minus_one):
        raise FrameError(f'V1 frame length {len(body)} does not match Len-1={len_minus_one}')
    data, received = body[:-2], int.from_bytes(body[-2:], 'little')
    expected = crc_v1(opcode, len_minus_one, data)
    if received != expected:
        raise FrameCrcError(f'CRC 0x{received:04X} received, 0x{expected:04X} expected')
    return data


# ---------------------------------------------------------------------------- V2 (USB)


def _stuff(raw: bytes) -> bytes:
    return raw.replace(bytes((DLE,)), bytes((DLE, DLE)))


def encode_v2(opcode: int, data: bytes) -> bytes:
    """Whole V2 frame in wire order, with DLE stuffing."""
    data = _pad(data)
    length = len(data) // 2
    crc = crc_v2(opcode, length, data)
    return bytes((DLE, STX)) + _stuff(bytes((opcode, length)) + data + crc.to_bytes(2, 'little'))


@dataclass
class V2Frame:
    opcode: int
    data: bytes


class V2Decoder:
    """Streaming V2 parser: ``feed(bytes)`` returns the complete frames.

    Bad CRCs are returned as :class:`FrameCrcError` instances in the list (the caller decides
    whether to log or raise); a DLE STX inside a frame restarts the frame (resynchronisation).
    """

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self._in_frame = False
        self._after_dle = False
        self._raw = bytearray()

    @property
    def idle(self) -> bool:
        return not self._in_frame and not self._after_dle

    def feed(self, chunk: bytes) -> list[V2Frame | FrameError]:
        out: list[V2Frame | FrameError] = []
        for byte in chunk:
            if self._after_dle:
                self._after_dle = False
                if byte == STX:
                    self._in_frame, self._raw = True, bytearray()
                    continue
                if byte == DLE and self._in_frame:
                    self._raw.append(DLE)
                else:
                    if self._in_frame:
                        out.append(FrameError(f'DLE followed by 0x{byte:02X} inside a frame'))
                    self._in_frame = False
                    continue
            elif byte == DLE:
                self._after_dle = True
                continue
            elif self._in_frame:
                self._raw.append(byte)
            else:
                continue  # noise between frames
            if self._in_frame and len(self._raw) >= 2:
                length = self._raw[1]
                if len(self._raw) == 2 + 2 * length + 2:
                    out.append(self._finish())
        return out

    def _finish(self) -> V2Frame | FrameError:
        raw = bytes(self._raw)
        self._in_frame, self._raw = False, bytearray()
        opcode, length = raw[0], raw[1]
        data, received = raw[2:-2], int.from_bytes(raw[-2:], 'little')
        expected = crc_v2(opcode, length, data)
        if received != expected:
            return FrameCrcError(f'CRC 0x{received:04X} received, 0x{expected:04X} expected')
        return V2Frame(opcode, data)


# ---------------------------------------------------------------------------- commands
# ReadObject / WriteObject payloads, identical in V1 and V2 (docs/hardware.md).


def read_request(index: int, subindex: int, node_id: int) -> bytes:
    return index.to_bytes(2, 'little') + bytes((subindex, node_id))


def write_request(index: int, subindex: int, node_id: int, value: bytes) -> bytes:
    if len(value) != 4:
        raise ValueError('WriteObject carries exactly 4 data bytes')
    return read_request(index, subindex, node_id) + value


def parse_object_request(data: bytes) -> tuple[int, int, int, bytes]:
    """Device side: (index, subindex, node_id, value bytes) of a Read/WriteObject payload."""
    if len(data) < 4:
        raise FrameError('object request shorter than 4 bytes')
    return int.from_bytes(data[0:2], 'little'), data[2], data[3], bytes(data[4:8])


def read_answer(error_code: int, value: bytes = b'\x00' * 4) -> bytes:
    return error_code.to_bytes(4, 'little') + value.ljust(4, b'\x00')[:4]


def write_answer(error_code: int) -> bytes:
    return error_code.to_bytes(4, 'little')


def parse_answer(data: bytes) -> tuple[int, bytes]:
    """Host side: (error_code, value bytes) of a ReadObject or WriteObject answer."""
    if len(data) < 4:
        raise FrameError(f'answer of {len(data)} bytes is shorter than the error code')
    return int.from_bytes(data[0:4], 'little'), bytes(data[4:8])
