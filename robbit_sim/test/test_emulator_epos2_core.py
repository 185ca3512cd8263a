"""EPOS2 emulator core, pure (bytes in, bytes out, time passed in): no pty, no threads.

Byte-exact against the reference §1.6 frames (shared with the driver tests), the V1
handshake, abort codes, the CiA 402 state machine and the fault injection.
"""

import pytest

from robbit_protocols.epos2 import framing, vectors
from robbit_protocols.epos2 import objects as od
from robbit_sim.emulators.epos2_emulator import IDLE, Epos2Core, Epos2Drive

ACK, NACK = b'O', b'F'


class Host:
    """Plays the host side of V1 against a core, step by step, with explicit time."""

    def __init__(self, core):
        self.core, self.now = core, 0.0

    def send(self, data, dt=0.001):
        self.core.receive(data, self.now)
        self.now += dt
        return self.core.transmit(self.now)

    def transaction(self, frame):
        assert self.send(frame[:1]) == ACK
        assert self.send(frame[1:]) == ACK + b'\x00'  # end ack, then the answer opcode
        body = self.send(ACK)
        assert self.send(ACK) == b''
        return framing.decode_v1(0, body)

    def read(self, obj):
        frame = framing.encode_v1(0x10, framing.read_request(obj.index, obj.subindex, 1))
        code, value = framing.parse_answer(self.transaction(frame))
        return code, od.decode(obj, value)

    def write(self, obj, value):
        payload = framing.write_request(obj.index, obj.subindex, 1, od.encode(obj, value))
        return framing.parse_answer(self.transaction(framing.encode_v1(0x11, payload)))[0]


@pytest.fixture
def host():
    drive = Epos2Drive(feedback=lambda: (-1234, 0x0437, 250))
    return Host(Epos2Core(drive, processing_delay=0.0, frame_timeout=0.05, ack_timeout=0.05))


@pytest.mark.parametrize(
    'vector', [v for v in vectors.REQUESTS if v.opcode == 0x10], ids=lambda v: v.purpose
)
def test_read_vectors_answer_byte_exact(host, vector):
    answer = host.transaction(vector.wire)
    expected = {0x6041: 0x0140, 0x606C: 0x0437, 0x2028: 0x0437}[vector.index]
    assert answer == framing.read_answer(0, od.encode(od.BY_KEY[(vector.index, 0)], expected))
    if vector.index == 0x606C:  # value 0x0437: exactly the reference answer frame
        assert framing.encode_v1(0, answer) == vectors.ANSWERS[0].wire


@pytest.mark.parametrize(
    'vector', [v for v in vectors.REQUESTS if v.opcode == 0x11], ids=lambda v: v.purpose
)
def test_write_vectors_answer_no_error(host, vector):
    assert framing.encode_v1(0, host.transaction(vector.wire)) == vectors.ANSWERS[3].wire


def test_unknown_object_answers_the_research_error_frame(host):
    frame = framing.encode_v1(0x10, framing.read_request(0x1234, 0, 1))
    assert framing.encode_v1(0, host.transaction(frame)) == vectors.ANSWERS[2].wire


def test_abort_codes(host):
    assert (
        host.read(od.ObjectDef('x', 0x6410, 0x09, 'u16', 'rw'))[0]
        == od.ERR_SUBINDEX_DOES_NOT_EXIST
    )
    assert host.write(od.ObjectDef('sw', 0x6041, 0, 'u16', 'rw'), 1) == od.ERR_READ_ONLY
    assert host.write(od.MODES_OF_OPERATION, 42) == od.ERR_VALUE_RANGE
    too_wide = framing.write_request(0x2030, 0, 1, bytes.fromhex('00 00 01 00'))
    code = framing.parse_answer(host.transaction(framing.encode_v1(0x11, too_wide)))[0]
    assert code == od.ERR_VALUE_TOO_HIGH
    wrong_node = framing.read_request(0x6041, 0, 5)
    code = framing.parse_answer(host.transaction(framing.encode_v1(0x10, wrong_node)))[0]
    assert code == od.ERR_NODE_ID


def test_cia402_bring_up_and_current_mode(host):
    applied = []
    host.core.drive.on_current_setpoint = applied.append
    assert host.write(od.MODES_OF_OPERATION, -3) == 0
    assert host.read(od.MODES_OF_OPERATION_DISPLAY) == (0, -3)
    assert host.write(od.CURRENT_SETTING_VALUE, 700) == 0
    assert applied[-1] == 0  # not enabled: no current
    for cw, state in (
        (0x0006, od.READY_TO_SWITCH_ON),
        (0x0007, od.SWITCHED_ON),
        (0x000F, od.OPERATION_ENABLED),
    ):
        assert host.write(od.CONTROLWORD, cw) == 0
        assert od.device_state(host.read(od.STATUSWORD)[1]) == state
    assert applied[-1] == 700
    assert host.write(od.CURRENT_SETTING_VALUE, -20000) == 0
    assert applied[-1] == -10000  # clamped to 0x6410/02
    host.core.drive.trip_fault('over-current')
    assert host.read(od.STATUSWORD)[1] == 0x0108 and applied[-1] == 0
    assert host.write(od.CONTROLWORD, 0x0080) == 0  # rising edge of bit 7
    assert host.read(od.STATUSWORD)[1] == 0x0140
    assert host.write(od.CONTROLWORD, 0x0006) == 0
    assert host.write(od.CONTROLWORD, 0x000F) == 0  # maxon's direct 0x0006 -> 0x000F
    assert host.read(od.STATUSWORD)[1] == 0x0137


def test_bad_crc_from_host_gets_f_and_the_core_returns_to_idle(host):
    frame = bytearray(vectors.REQUESTS[0].wire)
    frame[-1] ^= 0xFF
    assert host.send(frame[:1]) == ACK
    assert host.send(bytes(frame[1:])) == NACK
    assert host.core.state == IDLE and host.core.stats.rx_crc_errors == 1
    host.transaction(vectors.REQUESTS[0].wire)


def test_partial_frame_is_dropped_after_the_frame_timeout(host):
    assert host.send(vectors.REQUESTS[0].wire[:4], dt=0.1) == ACK
    assert host.core.state == IDLE and host.core.stats.frame_timeouts == 1


def test_host_f_and_unacknowledged_answers_reset_the_core(host):
    wire = vectors.REQUESTS[0].wire
    host.send(wire[:1])
    host.send(wire[1:])
    host.send(ACK)
    host.send(NACK)
    assert host.core.stats.host_nacks == 1 and host.core.state == IDLE
    host.send(wire[:1])
    host.send(wire[1:], dt=0.2)  # host never says 'O' to the 0x00
    assert host.core.transmit(host.now) == b'' and host.core.state == IDLE


def test_new_opcode_while_waiting_for_an_ack_resynchronises(host):
    wire = vectors.REQUESTS[0].wire
    host.send(wire[:1])
    host.send(wire[1:])  # core now waits for the host's 'O'
    host.transaction(wire)  # host gave up and starts again
    assert host.core.stats.resyncs == 1


def test_injected_faults_at_byte_level(host):
    wire = vectors.REQUESTS[0].wire
    host.core.f_reply(stage='ready')
    assert host.send(wire[:1]) == NACK
    host.core.f_reply(stage='end')
    assert host.send(wire[:1]) == ACK and host.send(wire[1:]) == NACK
    host.core.crc_error()
    host.send(wire[:1])
    host.send(wire[1:])
    with pytest.raises(framing.FrameCrcError):
        framing.decode_v1(0, host.send(ACK))
    host.send(NACK)
    host.core.drop_bytes(1, 'tx')
    assert host.send(wire[:1]) == b''  # the ready ack is lost
    host.core.drop_bytes(1, 'rx', skip=3)  # the 4th host byte is lost
    host.now += 1.0
    host.core.transmit(host.now)
    assert host.send(wire[:1]) == ACK and host.send(wire[1:]) == b''
    host.core.delay(0.02)
    host.now += 1.0
    host.core.transmit(host.now)
    host.send(wire[:1])
    assert host.send(wire[1:], dt=0.005) == ACK  # answer opcode not yet due
    assert host.core.transmit(host.now + 0.02) == b'\x00'


def test_v2_core_answers_a_v2_frame():
    core = Epos2Core(framing_name=framing.FRAMING_V2, processing_delay=0.0)
    core.receive(vectors.V2_READ_STATUSWORD, 0.0)
    [frame] = framing.V2Decoder().feed(core.transmit(0.0))
    assert framing.parse_answer(frame.data) == (0, bytes.fromhex('40 01 00 00'))


def test_a_three_word_write_object_writes_a_one_or_two_byte_object(host):
    """Issue 22: WriteObject is 4 words (Len-1 = 3); some open-source EPOS libraries send 3
    (Len-1 = 2: index, subindex + node, 2 data bytes) for 1- and 2-byte objects. The frame is
    length-delimited and CRC-checked, so the drive has every word; it takes them as the write
    zero-filled to 4 bytes (what maxon's library sends), as an expedited SDO write of that size.
    A write whose data cannot hold the object is refused with CiA 301's length abort."""

    def short_write(index, subindex, data: bytes):
        payload = framing.read_request(index, subindex, 1) + data
        frame = framing.encode_v1(0x11, payload)
        assert frame[1] == len(payload) // 2 - 1  # Len-1 on the wire
        return framing.parse_answer(host.transaction(frame))[0]

    assert short_write(0x6060, 0, bytes.fromhex('FD 00')) == od.ERR_NONE  # INT8: -3
    assert host.read(od.MODES_OF_OPERATION_DISPLAY) == (0, -3)
    assert short_write(0x6040, 0, bytes.fromhex('06 00')) == od.ERR_NONE  # UINT16 controlword
    assert od.device_state(host.read(od.STATUSWORD)[1]) == od.READY_TO_SWITCH_ON
    assert short_write(0x2030, 0, bytes.fromhex('F4 01')) == od.ERR_NONE  # INT16: 500 mA
    assert host.read(od.CURRENT_SETTING_VALUE) == (0, 500)
    # a 4-byte object needs the 4 data bytes; no data word at all is no write either
    assert short_write(0x6410, 0x04, bytes.fromhex('10 27')) == od.ERR_LENGTH_TOO_LOW
    assert short_write(0x6040, 0, b'') == od.ERR_LENGTH_TOO_LOW
    assert short_write(0x6040, 0, bytes(6)) == od.ERR_LENGTH_TOO_HIGH
    # the protocol's own 4-word frame is unchanged
    assert host.write(od.CONTROLWORD, 0x000F) == 0
