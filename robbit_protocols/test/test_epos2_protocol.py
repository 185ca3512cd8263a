"""EPOS2 protocol layers against the reference test frames (docs/hardware.md).

Pure tests, no port: the same vectors (robbit_protocols.epos2.vectors) check the emulator in
robbit_sim/test/test_emulator_epos2_core.py.
"""

import pytest

from robbit_protocols.epos2 import crc, framing, vectors
from robbit_protocols.epos2 import objects as od


@pytest.mark.parametrize('vector', vectors.REQUESTS, ids=lambda v: v.purpose)
def test_request_frames_match_the_research_vectors(vector):
    payload = framing.read_request(vector.index, vector.subindex, vectors.NODE_ID)
    if vector.value is not None:
        payload = framing.write_request(
            vector.index, vector.subindex, vectors.NODE_ID, vector.value
        )
    assert framing.encode_v1(vector.opcode, payload) == vector.wire


@pytest.mark.parametrize('vector', vectors.REQUESTS + vectors.ANSWERS, ids=lambda v: v.purpose)
def test_both_crc_formulations_agree_and_the_receiver_check_is_zero(vector):
    wire = vector.wire
    opcode, len_minus_one, data = wire[0], wire[1], wire[2:-2]
    sent = int.from_bytes(wire[-2:], 'little')
    assert crc.crc_v1(opcode, len_minus_one, data) == sent
    assert crc.crc_v1_xmodem(opcode, len_minus_one, data) == sent
    # plain word algorithm over all words including the CRC word gives 0 (EPOS4 guide)
    words = [(opcode << 8) | len_minus_one, *crc.data_words(data), sent]
    assert crc.crc_ccitt_words(words, augment=False) == 0


@pytest.mark.parametrize(('words', 'expected'), vectors.EPOS4_GUIDE_CRCS)
def test_maxon_published_crc_examples(words, expected):
    assert crc.crc_ccitt_words(words) == expected


@pytest.mark.parametrize('vector', vectors.ANSWERS, ids=lambda v: v.purpose)
def test_answer_frames_decode(vector):
    data = framing.decode_v1(vector.wire[0], vector.wire[1:])
    code, value = framing.parse_answer(data)
    assert code == vector.error_code
    if vector.value is not None:
        assert value == vector.value


def test_answer_values_are_masked_and_sign_extended():
    _, value = framing.parse_answer(framing.decode_v1(0, vectors.ANSWERS[1].wire[1:]))
    assert od.decode(od.VELOCITY_ACTUAL_VALUE, value) == -1234
    # a 16-bit object with garbage in the upper bytes (unspecified on a real EPOS2)
    assert od.decode(od.CURRENT_ACTUAL_VALUE, bytes.fromhex('2E FB 12 34')) == -1234
    assert od.decode(od.STATUSWORD, bytes.fromhex('37 01 FF FF')) == 0x0137
    assert od.encode(od.CURRENT_SETTING_VALUE, -500) == bytes.fromhex('0C FE 00 00')
    with pytest.raises(ValueError):
        od.encode(od.CURRENT_SETTING_VALUE, 40000)


def test_corrupted_frame_is_rejected():
    wire = bytearray(vectors.ANSWERS[0].wire)
    wire[6] ^= 0x01
    with pytest.raises(framing.FrameCrcError):
        framing.decode_v1(wire[0], bytes(wire[1:]))
    with pytest.raises(framing.FrameError):
        framing.decode_v1(wire[0], bytes(wire[1:-1]))


def test_v2_frame_matches_the_research_vector_and_round_trips_with_stuffing():
    payload = framing.read_request(0x6041, 0, vectors.NODE_ID)
    assert framing.encode_v2(framing.OP_READ_OBJECT, payload) == vectors.V2_READ_STATUSWORD
    decoder = framing.V2Decoder()
    value = bytes.fromhex('90 90 02 90')  # DLEs in the data and in the CRC path
    wire = framing.encode_v2(0x11, framing.write_request(0x2030, 0, 1, value))
    assert wire.count(0x90) > 4  # stuffed
    frames = decoder.feed(b'\x55' + wire[:5]) + decoder.feed(wire[5:])  # noise, split reads
    assert len(frames) == 1 and frames[0].opcode == 0x11
    assert framing.parse_object_request(frames[0].data)[3] == value
    bad = bytearray(wire)
    bad[-1] ^= 0x01
    assert isinstance(decoder.feed(bytes(bad))[0], framing.FrameCrcError)


@pytest.mark.parametrize(('state', 'word'), od.STATUSWORDS.items())
def test_statusword_decoding_of_the_emulator_words(state, word):
    assert od.device_state(word) == state
    assert od.device_state(word | 0x0480) == state  # warning, target reached bits


def test_abort_text_names_the_code():
    assert 'object does not exist' in od.abort_text(0x06020000)
    assert '0x12345678' in od.abort_text(0x12345678)
