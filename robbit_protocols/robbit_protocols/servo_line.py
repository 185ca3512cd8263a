"""The brake servo's line protocol (docs/hardware.md, "Servo line protocol"), ROS-free.

The project's own protocol, ASCII lines ending in ``\\n`` at 115200 8N1; every command carries
a sequence number and gets exactly one reply::

    host -> Arduino                      Arduino -> host
    B <seq> <0|1>   brake release/engage  OK <seq> <state> <pulse_us> <t_ms>
    W <seq> <us>    raw pulse width [us]  ERR <seq> <code>     (seq '-' if unreadable)
    P <seq>         ping                  READY robbit-brake <version> <pulse_min> <pulse_max>
    Q <seq>         query                                      (at boot, once)

``seq`` 0..255, ``state`` E (engaged), R (released) or U (a W pulse that is neither),
``t_ms`` the Arduino's millis(); W clamps to [pulse_min, pulse_max] and answers the clamped
width.  Error codes: BADCMD, BADARG, BADSEQ, OVERFLOW (line longer than 31 characters).

The grammar is shared by the host side (``robbit_control.servo_client``) and the emulator
(``robbit_sim.emulators.arduino_emulator``).  Pulse widths are device units [µs] (Parallax
standard servo: 1000-2000 µs nominal, 750-2250 µs absolute endpoints, docs/hardware.md).
"""

from __future__ import annotations

from dataclasses import dataclass

PULSE_MIN_US = 750
PULSE_MAX_US = 2250


def checked_pulse_widths(engage_us: int, release_us: int) -> tuple[int, int]:
    """(engage, release) as ints; ValueError when one is outside the servo's endpoints."""
    for name, value in (('engage', engage_us), ('release', release_us)):
        if not PULSE_MIN_US <= value <= PULSE_MAX_US:
            raise ValueError(f'{name} pulse {value} us outside {PULSE_MIN_US}-{PULSE_MAX_US} us')
    return int(engage_us), int(release_us)


MAX_LINE = 31  # characters before '\n'; the sketch's buffer is 32 bytes
SEQ_MODULO = 256
VERBS = ('B', 'W', 'P', 'Q')
STATES = ('E', 'R', 'U')
ERROR_CODES = ('BADCMD', 'BADARG', 'BADSEQ', 'OVERFLOW')
BANNER = 'robbit-brake'


@dataclass(frozen=True)
class Ready:
    version: str
    pulse_min: int
    pulse_max: int


@dataclass(frozen=True)
class Ok:
    seq: int
    state: str
    pulse_us: int
    t_ms: int


@dataclass(frozen=True)
class Err:
    seq: int | None  # None: the Arduino could not read the seq ('-')
    code: str


@dataclass(frozen=True)
class Command:
    verb: str
    seq: int
    args: tuple[int, ...]


class GrammarError(ValueError):
    def __init__(self, code: str, seq: int | None = None) -> None:
        super().__init__(code)
        self.code = code
        self.seq = seq


def format_command(verb: str, seq: int, *args: int) -> bytes:
    return (' '.join([verb, str(seq), *(str(int(a)) for a in args)]) + '\n').encode('ascii')


def _number(text: str) -> int | None:
    return int(text) if text.isdigit() and len(text) <= 5 else None


def parse_command(line: str) -> Command:
    """Device side: a command line (without '\\n'); raises GrammarError(code, seq)."""
    tokens = line.split()
    if len(tokens) < 2:
        raise GrammarError('BADSEQ')
    seq = _number(tokens[1])
    if seq is None or seq >= SEQ_MODULO:
        raise GrammarError('BADSEQ')
    verb, args = tokens[0], tokens[2:]
    if verb not in VERBS:
        raise GrammarError('BADCMD', seq)
    values = tuple(_number(a) for a in args)
    wanted = {'B': 1, 'W': 1, 'P': 0, 'Q': 0}[verb]
    if len(values) != wanted or None in values:
        raise GrammarError('BADARG', seq)
    if verb == 'B' and values[0] not in (0, 1):
        raise GrammarError('BADARG', seq)
    return Command(verb, seq, values)  # type: ignore[arg-type]


def format_ready(version: str, pulse_min: int, pulse_max: int) -> bytes:
    return f'READY {BANNER} {version} {pulse_min} {pulse_max}\n'.encode('ascii')


def format_ok(seq: int, state: str, pulse_us: int, t_ms: int) -> bytes:
    return f'OK {seq} {state} {pulse_us} {t_ms}\n'.encode('ascii')


def format_err(seq: int | None, code: str) -> bytes:
    return f'ERR {"-" if seq is None else seq} {code}\n'.encode('ascii')


def parse_reply(line: str) -> Ready | Ok | Err | None:
    """Host side: a reply line (without '\\n'); None if it is not in the grammar."""
    tokens = line.split()
    try:
        if tokens[0] == 'OK' and len(tokens) == 5 and tokens[2] in STATES:
            return Ok(int(tokens[1]), tokens[2], int(tokens[3]), int(tokens[4]))
        if tokens[0] == 'ERR' and len(tokens) == 3:
            return Err(None if tokens[1] == '-' else int(tokens[1]), tokens[2])
        if tokens[0] == 'READY' and len(tokens) == 5 and tokens[1] == BANNER:
            return Ready(tokens[2], int(tokens[3]), int(tokens[4]))
    except (IndexError, ValueError):
        return None
    return None
