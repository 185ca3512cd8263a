"""Test frames of docs/hardware.md (V1, node 1), in wire order.

One place for the vectors, imported by the driver tests (robbit_control/test) and the
emulator tests (robbit_sim/test).  They come from the reference own encoder, cross-checked
against maxon's published EPOS4 CRC examples, not from a capture of a real EPOS2.
"""

from __future__ import annotations

from typing import NamedTuple


class RequestVector(NamedTuple):
    purpose: str
    opcode: int
    index: int
    subindex: int
    value: bytes | None  # WriteObject data (4 bytes); None for ReadObject
    wire: bytes


class AnswerVector(NamedTuple):
    purpose: str
    error_code: int
    value: bytes | None  # ReadObject data (4 bytes); None for a WriteObject answer
    wire: bytes


NODE_ID = 1

REQUESTS = (
    RequestVector(
        'read statusword 0x6041', 0x10, 0x6041, 0, None, bytes.fromhex('10 01 41 60 00 01 AB F0')
    ),
    RequestVector(
        'read velocity actual 0x606C',
        0x10,
        0x606C,
        0,
        None,
        bytes.fromhex('10 01 6C 60 00 01 3C 34'),
    ),
    RequestVector(
        'read velocity averaged 0x2028',
        0x10,
        0x2028,
        0,
        None,
        bytes.fromhex('10 01 28 20 00 01 CD 9B'),
    ),
    RequestVector(
        'write controlword 0x000F',
        0x11,
        0x6040,
        0,
        bytes.fromhex('0F 00 00 00'),
        bytes.fromhex('11 03 40 60 00 01 0F 00 00 00 52 EF'),
    ),
    RequestVector(
        'write mode of operation -3',
        0x11,
        0x6060,
        0,
        bytes.fromhex('FD 00 00 00'),
        bytes.fromhex('11 03 60 60 00 01 FD 00 00 00 96 0C'),
    ),
    RequestVector(
        'write current +500 mA',
        0x11,
        0x2030,
        0,
        bytes.fromhex('F4 01 00 00'),
        bytes.fromhex('11 03 30 20 00 01 F4 01 00 00 F4 F8'),
    ),
    RequestVector(
        'write current -500 mA',
        0x11,
        0x2030,
        0,
        bytes.fromhex('0C FE 00 00'),
        bytes.fromhex('11 03 30 20 00 01 0C FE 00 00 A4 F9'),
    ),
)

ANSWERS = (
    AnswerVector(
        'read answer 0x0437',
        0,
        bytes.fromhex('37 04 00 00'),
        bytes.fromhex('00 03 00 00 00 00 37 04 00 00 80 A7'),
    ),
    AnswerVector(
        'read answer -1234',
        0,
        bytes.fromhex('2E FB FF FF'),
        bytes.fromhex('00 03 00 00 00 00 2E FB FF FF DE 2C'),
    ),
    AnswerVector(
        'read answer error 0x06020000',
        0x06020000,
        bytes(4),
        bytes.fromhex('00 03 00 00 02 06 00 00 00 00 26 E4'),
    ),
    AnswerVector('write answer no error', 0, None, bytes.fromhex('00 01 00 00 00 00 51 AA')),
)

# V2 (USB) ReadObject 0x6041, node 1: DLE STX OpCode Len(words) data CRC.
V2_READ_STATUSWORD = bytes.fromhex('90 02 10 02 41 60 00 01 64 CF')

# maxon EPOS4 Communication Guide examples (V2 header word, docs/hardware.md): the frame words
# (header and data, without the appended zero word) -> CRC.
EPOS4_GUIDE_CRCS = (
    ((0x0260, 0xB001, 0x0030), 0x622E),
    ((0x0400, 0x0000, 0x0000, 0x9001, 0x0000), 0x5C9A),
)
