"""The brake Arduino's firmware (firmware/robbit_servo/robbit_servo.ino): built, run, checked.

- Its command table against the host's grammar (robbit_control.servo_link), from the source:
  always (no toolchain needed).
- Built for an Uno (ATmega328P) with arduino-builder and Debian's Arduino AVR core.
- Run in simavr (firmware/simavr/uno_pty.c, built here against libsimavr) with its UART on a
  pty: the host's own ServoLink talks to it (READY, seq/ack, pulse commands, clamping), the
  Timer1 pulse on pin 9 follows, and every reply equals the Arduino emulator's
  (robbit_sim.emulators.arduino_emulator) for the same line, valid or not.

The toolchain comes from tools/install_system_deps.sh (make setup / .ci/run as root); without
it the build and simavr tests skip with that reason.
"""

from __future__ import annotations

import os
import pathlib
import re
import shutil
import subprocess
import threading
import time

import pytest

from robbit_control.servo_client import ServoClient
from robbit_protocols import servo_line as sl

ROOT = pathlib.Path(__file__).resolve().parents[1]
SKETCH = ROOT / 'firmware' / 'robbit_servo' / 'robbit_servo.ino'
HARNESS = ROOT / 'firmware' / 'simavr' / 'uno_pty.c'
ARDUINO_HARDWARE = pathlib.Path('/usr/share/arduino/hardware')
BUILDER_PLATFORM = pathlib.Path('/usr/share/arduino-builder')
SIMAVR_INCLUDE = pathlib.Path('/usr/include/simavr')
INSTALL_HINT = 'run tools/install_system_deps.sh as root (make setup does it)'


def source_constant(name: str) -> str:
    match = re.search(rf'\b{name}\b\s*(?:\[\])?\s*=\s*"?([^";]+)"?;', SKETCH.read_text())
    assert match, f'{name} not found in {SKETCH}'
    return match.group(1).strip()


def test_firmware_command_table_matches_the_host_grammar():
    text = SKETCH.read_text()
    verbs = sorted(set(re.findall(r"case '([A-Z])':", text)))
    assert verbs == sorted(sl.VERBS)
    codes = set(re.findall(r'replyErr\([^,]+, F\("([A-Z]+)"\)\)', text))
    assert codes == set(sl.ERROR_CODES)
    assert int(source_constant('LINE_MAX')) == sl.MAX_LINE
    assert f'READY {sl.BANNER} ' in text
    states = set(re.findall(r"return '([A-Z])';", text))
    assert states == set(sl.STATES)


def test_emulator_defaults_are_the_firmware_constants():
    from robbit_sim.emulators.arduino_emulator import ArduinoServoCore

    core = ArduinoServoCore()
    assert core.version == source_constant('VERSION')
    assert core.pulse_min == int(source_constant('PULSE_MIN_US'))
    assert core.pulse_max == int(source_constant('PULSE_MAX_US'))
    assert core.engage_us == int(source_constant('ENGAGE_US'))
    assert core.release_us == int(source_constant('RELEASE_US'))


# ------------------------------------------------------------------------------- build


@pytest.fixture(scope='module')
def firmware_elf(tmp_path_factory) -> pathlib.Path:
    if shutil.which('arduino-builder') is None or not (ARDUINO_HARDWARE / 'arduino').is_dir():
        pytest.skip(f'arduino-builder / arduino-core-avr not installed: {INSTALL_HINT}')
    build = tmp_path_factory.mktemp('firmware')
    cmd = [
        'arduino-builder',
        '-compile',
        '-hardware',
        str(BUILDER_PLATFORM),
        '-hardware',
        str(ARDUINO_HARDWARE),
        '-tools',
        '/usr/bin',
        '-fqbn',
        'arduino:avr:uno',
        '-build-path',
        str(build),
        '-warnings',
        'all',
        # Debian's core (1.8.7) uses DECIMAL_DIG, which gcc-avr 5.4's float.h defines for C
        # only; gcc 7 (Arduino's own toolchain) defines it for C++ too, as this does.
        '-prefs=compiler.cpp.extra_flags=-DDECIMAL_DIG=__DECIMAL_DIG__',
        str(SKETCH),
    ]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    sketch_warnings = [line for line in out.stdout.splitlines() if 'robbit_servo.ino:' in line]
    assert not sketch_warnings, '\n'.join(sketch_warnings)
    assert 'Sketch uses' in out.stdout
    elf = build / 'robbit_servo.ino.elf'
    assert elf.is_file() and (build / 'robbit_servo.ino.hex').is_file()
    return elf


def test_firmware_builds_for_the_uno(firmware_elf):
    size = (
        subprocess.run(['avr-size', str(firmware_elf)], capture_output=True, text=True, check=True)
        .stdout.split('\n')[1]
        .split()
    )
    text, data, bss = (int(v) for v in size[:3])
    assert text + data <= 32256  # Uno flash minus the Optiboot bootloader
    assert data + bss <= 2048 - 512  # RAM, with room left for the stack


# ------------------------------------------------------------------------------- simavr


class Uno:
    """The firmware in simavr; ``port`` is its UART's pty, ``pulses`` the (width, period) [us]
    of pin 9 as they change. The CPU starts when the host opens the port (:meth:`boot`)."""

    def __init__(self, harness: pathlib.Path, elf: pathlib.Path) -> None:
        self.proc = subprocess.Popen(
            [str(harness), str(elf)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        self.port = None
        for line in self.proc.stdout:
            if line.startswith('PTY '):
                self.port = line.split()[1]
                break
        assert self.port, f'no pty from the simavr harness: {self.proc.stderr.read()}'
        self.pulses: list[tuple[int, int]] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            if line.startswith('PULSE '):
                width, period = line.split()[1:3]
                self.pulses.append((int(width), int(period)))

    def boot(self) -> None:
        self.proc.stdin.write('go\n')
        self.proc.stdin.flush()

    def wait_pulse(self, width: int, timeout: float = 5.0) -> None:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if self.pulses and self.pulses[-1] == (width, 20000):
                return
            time.sleep(0.01)
        raise AssertionError(f'pin 9 never carried {width} us / 20 ms: {self.pulses}')

    def stop(self) -> None:
        self.proc.terminate()
        try:
            self.proc.wait(5)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(5)


@pytest.fixture(scope='module')
def harness(firmware_elf, tmp_path_factory) -> pathlib.Path:
    compiler = shutil.which('cc') or shutil.which('gcc')
    if compiler is None or not (SIMAVR_INCLUDE / 'sim_avr.h').is_file():
        pytest.skip(f'simavr (libsimavr-dev) or a C compiler not installed: {INSTALL_HINT}')
    binary = tmp_path_factory.mktemp('simavr') / 'uno_pty'
    cmd = [compiler, '-O2', '-Wall', '-Werror', f'-I{SIMAVR_INCLUDE}', str(HARNESS)]
    cmd += ['-o', str(binary), '-lsimavrparts', '-lsimavr', '-lpthread']
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    return binary


@pytest.fixture
def uno(harness, firmware_elf):
    board = Uno(harness, firmware_elf)
    yield board
    board.stop()


def open_link(uno: Uno) -> ServoClient:
    """The host's ServoClient on the Uno's pty; the CPU boots as the port opens (a DTR reset)."""
    import serial

    def factory(port, **options):
        handle = serial.serial_for_url(port, **options)
        uno.boot()
        return handle

    return ServoClient(uno.port, reply_timeout=0.5, ready_timeout=5.0, serial_factory=factory)


def test_real_firmware_answers_the_host_link(uno):
    link = open_link(uno)
    try:
        ready = link.open()
        assert ready == sl.Ready(source_constant('VERSION'), 1000, 2000)
        uno.wait_pulse(1100)  # the safe state (released) from boot
        replies = [
            link.set_brake(True),
            link.set_pulse(1234),
            link.set_pulse(5000),  # clamped to the top of the range
            link.set_pulse(10),  # and to the bottom
            link.ping(),
            link.query(),
            link.set_brake(False),
        ]
        expected = [
            ('E', 1900),
            ('U', 1234),
            ('U', 2000),
            ('U', 1000),
            ('U', 1000),
            ('U', 1000),
            ('R', 1100),
        ]
        assert [(r.state, r.pulse_us) for r in replies] == expected
        assert [r.seq for r in replies] == list(range(1, 8))  # one ack per seq, in order
        times = [r.t_ms for r in replies]
        assert times == sorted(times) and times[-1] > 0  # millis() since boot
        assert link.stats.retries == 0 and link.stats.garbage_lines == 0
        pins = [w for w, _ in uno.pulses]
        for width in (1100, 1900, 1234, 2000, 1000):
            assert width in pins, pins  # each width reached pin 9 at 50 Hz
        uno.wait_pulse(1100)
    finally:
        link.close()


# Lines a host (or line noise) may send; each must get the same reply from both.
LINES = [
    b'P 1',
    b'B 2 1',
    b'B 3 0',
    b'W 4 1500',
    b'W 5 99999',
    b'W 6 0',
    b'Q 7',
    b'B 255 1',
    b'B 256 1',
    b'B x 1',
    b'X 9',
    b'BB 9 1',
    b'B 9 2',
    b'B 9',
    b'B 9 1 1',
    b'W 9 -5',
    b'W 9 123456',
    b'P 9 1',
    b'',
    b'B',
    b'  Q   10  ',
    b'B 11 1\r',
    b'W 12 ' + b'1' * 40,
]


def test_firmware_replies_equal_the_emulator(uno):
    import serial

    from robbit_sim.emulators.arduino_emulator import ArduinoServoCore

    with serial.serial_for_url(uno.port, baudrate=115200, timeout=1.0) as port:
        uno.boot()
        assert port.readline().startswith(b'READY robbit-brake')
        core = ArduinoServoCore(boot_time=0.0, reset_on_open=False)
        now = 1.0
        for line in LINES:
            port.write(line + b'\n')
            firmware = port.readline().decode('ascii').strip()
            core.receive(line + b'\n', now)
            emulated = core.transmit(now + 1.0).decode('ascii').strip()
            now += 2.0

            def without_time(reply: str) -> list[str]:
                tokens = reply.split()
                return tokens[:4] if tokens[:1] == ['OK'] else tokens

            assert without_time(firmware) == without_time(emulated), line


def test_harness_reports_a_crashing_firmware(harness, tmp_path):
    """A firmware that stops (here: an ELF of the wrong kind) is an error, not a hang."""
    bogus = tmp_path / 'bogus.elf'
    bogus.write_bytes(b'not an elf')
    out = subprocess.run(
        [str(harness), str(bogus)], input='go\n', capture_output=True, text=True, timeout=30
    )
    assert out.returncode != 0 and 'cannot read' in out.stderr


def test_toolchain_install_script_is_there():
    script = ROOT / 'tools' / 'install_system_deps.sh'
    assert script.is_file() and os.access(script, os.X_OK)
    text = script.read_text()
    for package in ('arduino-builder', 'arduino-core-avr', 'simavr', 'libsimavr-dev'):
        assert package in text
