"""The brake servo line grammar (robbit_protocols.servo_line), pure: both directions.

The link over a real pty against the Arduino emulator is tested in
tests/test_emulator_arduino.py (the driver against the emulator: above both packages).
"""

import pytest

from robbit_protocols import servo_line as sl


@pytest.mark.parametrize(
    ('line', 'expected'),
    [
        ('B 7 1', sl.Command('B', 7, (1,))),
        ('B 255 0', sl.Command('B', 255, (0,))),
        ('W 0 1500', sl.Command('W', 0, (1500,))),
        ('P 12', sl.Command('P', 12, ())),
        ('Q  3 ', sl.Command('Q', 3, ())),
    ],
)
def test_commands_parse(line, expected):
    assert sl.parse_command(line) == expected
    assert (
        sl.format_command(expected.verb, expected.seq, *expected.args).decode()
        == ' '.join(line.split()) + '\n'
    )


@pytest.mark.parametrize(
    ('line', 'code', 'seq'),
    [
        ('', 'BADSEQ', None),
        ('B', 'BADSEQ', None),
        ('B x 1', 'BADSEQ', None),
        ('B 256 1', 'BADSEQ', None),
        ('X 4', 'BADCMD', 4),
        ('B 4 2', 'BADARG', 4),
        ('B 4', 'BADARG', 4),
        ('W 4 -5', 'BADARG', 4),
        ('P 4 1', 'BADARG', 4),
    ],
)
def test_bad_commands_give_the_error_code(line, code, seq):
    with pytest.raises(sl.GrammarError) as info:
        sl.parse_command(line)
    assert (info.value.code, info.value.seq) == (code, seq)


def test_replies_round_trip():
    assert sl.parse_reply(sl.format_ok(9, 'E', 1900, 123456).decode()) == sl.Ok(
        9, 'E', 1900, 123456
    )
    assert sl.parse_reply(sl.format_err(None, 'OVERFLOW').decode()) == sl.Err(None, 'OVERFLOW')
    assert sl.parse_reply(sl.format_err(3, 'BADCMD').decode()) == sl.Err(3, 'BADCMD')
    assert sl.parse_reply(sl.format_ready('1.0', 1000, 2000).decode()) == sl.Ready(
        '1.0', 1000, 2000
    )
    for garbage in ('', 'OK', 'OK 1 X 1 2', 'O# 1 E 1900 5', 'READY other 1 2 3', 'ERR 1'):
        assert sl.parse_reply(garbage) is None
