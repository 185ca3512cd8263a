"""CRC-CCITT of the maxon EPOS2 serial protocols (docs/hardware.md).

maxon computes the CRC over 16-bit words: polynomial 0x1021, initial value 0, MSB first, no
reflection, no final XOR, with one zero word appended ("augmented" form).  The result is sent
low byte first.  The same value is CRC-16/XMODEM over the bytes of each word taken high byte
first; both formulations are here so that the tests can check one against the other.

* V1 (RS232): first word ``(OpCode << 8) | (Len-1)``, then the data words.
* V2 (USB):   first word ``OpCode | (Len << 8)``, then the data words.

Data words are formed from the little-endian byte stream (``data[0]`` is the low byte).
"""

from __future__ import annotations

from collections.abc import Iterable

POLYNOMIAL = 0x1021


def crc_ccitt_words(words: Iterable[int], augment: bool = True) -> int:
    """maxon's word-wise CRC-CCITT (CalcFieldCRC); ``augment`` appends the zero word."""
    crc = 0
    sequence = list(words)
    if augment:
        sequence.append(0)
    for word in sequence:
        shifter = 0x8000
        while shifter:
            carry = crc & 0x8000
            crc = (crc << 1) & 0xFFFF
            if word & shifter:
                crc |= 1
            if carry:
                crc ^= POLYNOMIAL
            shifter >>= 1
    return crc


def crc16_xmodem(data: bytes) -> int:
    """Standard CRC-16/XMODEM over bytes (poly 0x1021, init 0, no reflection, no xorout)."""
    crc = 0
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ POLYNOMIAL) if crc & 0x8000 else (crc << 1)
            crc &= 0xFFFF
    return crc


def data_words(data: bytes) -> list[int]:
    """Little-endian 16-bit words of ``data`` (zero-padded to an even length)."""
    if len(data) % 2:
        data = data + b'\x00'
    return [data[i] | (data[i + 1] << 8) for i in range(0, len(data), 2)]


def crc_v1(opcode: int, len_minus_one: int, data: bytes) -> int:
    """CRC of a V1 (RS232) frame: header word (OpCode<<8)|(Len-1), then the data words."""
    return crc_ccitt_words([(opcode << 8) | len_minus_one, *data_words(data)])


def crc_v2(opcode: int, length: int, data: bytes) -> int:
    """CRC of a V2 (USB) frame: header word OpCode|(Len<<8), then the data words."""
    return crc_ccitt_words([opcode | (length << 8), *data_words(data)])


def crc_v1_xmodem(opcode: int, len_minus_one: int, data: bytes) -> int:
    """The same V1 CRC computed as CRC-16/XMODEM over big-endian words (cross-check)."""
    swapped = b''.join(bytes((w >> 8, w & 0xFF)) for w in data_words(data))
    return crc16_xmodem(bytes((opcode, len_minus_one)) + swapped)
