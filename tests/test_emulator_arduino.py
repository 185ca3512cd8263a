"""Brake servo host link (robbit_control.servo_client) against the Arduino emulator.

The core is tested pure in robbit_sim/test/test_emulator_arduino_core.py; here the link over a
real pseudo-terminal,
where the emulator resets when pyserial opens the port, like an Uno on DTR.  Boot time and
timeouts are shortened to keep the file fast.
"""

import time

import pytest

from robbit_control.servo_client import ServoClient, ServoNackError, ServoTimeoutError
from robbit_sim.emulators.arduino_emulator import ArduinoEmulator

BOOT = 0.15


@pytest.fixture
def emulator(tmp_path):
    pulses = []
    emu = ArduinoEmulator(on_pulse=pulses.append, link=str(tmp_path / 'brake'), boot_time=BOOT)
    emu.pulses = pulses
    emu.start()
    yield emu
    emu.stop()


@pytest.fixture
def link(emulator):
    servo = ServoClient(emulator.port, reply_timeout=0.05, retries=2, ready_timeout=1.0)
    yield servo
    servo.close()


def test_open_waits_for_ready_after_the_reset(link, emulator):
    start = time.monotonic()
    ready = link.open()
    assert ready is not None and ready.pulse_min == 1000 and ready.pulse_max == 2000
    assert time.monotonic() - start >= BOOT * 0.9  # waited for the banner, not a sleep
    assert link.query().state == 'R'
    link.close()
    time.sleep(0.05)
    assert link.open() is not None and emulator.stats.boots >= 3  # reopen resets again


def test_commands_are_acknowledged_with_their_sequence_number(link, emulator):
    link.open()
    engaged = link.set_brake(True)
    released = link.set_brake(False)
    assert (engaged.state, engaged.pulse_us) == ('E', 1900)
    assert released.seq == (engaged.seq + 1) % 256 and released.state == 'R'
    assert link.set_pulse(2300).pulse_us == 2000  # clamped by the Arduino
    assert 0 < released.rtt < 0.05 and released.t_ms >= engaged.t_ms
    time.sleep(0.05)
    assert emulator.pulses[-1] == 2000 == emulator.output_pulse_us


def test_err_reply_is_raised_not_retried(link):
    link.open()
    with pytest.raises(ServoNackError, match='BADCMD'):
        link.command('Z')
    assert link.stats.retries == 0


@pytest.mark.parametrize(
    ('inject', 'counter'),
    [
        (lambda emu: emu.drop_reply(), 'timeouts'),
        (lambda emu: emu.delay(0.08), 'timeouts'),
        (lambda emu: emu.garble(), 'garbage_lines'),
        (lambda emu: emu.corrupt_rx(), 'damaged_commands'),
    ],
    ids=['drop_reply', 'delay', 'garble', 'corrupt_rx'],
)
def test_faults_are_retried(link, emulator, inject, counter):
    link.open()
    inject(emulator)
    assert link.set_brake(True).state == 'E'
    assert getattr(link.stats, counter) == 1 and link.stats.retries == 1


def test_late_reply_is_ignored_as_stale(link, emulator):
    link.open()
    emulator.delay(0.06)
    link.ping()  # first try times out, second answers
    time.sleep(0.02)
    link.ping()  # the late reply is dropped by seq
    assert link.stats.stale_replies == 1


def test_timeout_after_retries_then_recovery(link, emulator):
    link.open()
    emulator.disconnect()
    with pytest.raises(ServoTimeoutError, match='after 3 tries'):
        link.set_brake(True)
    emulator.reconnect()
    assert link.set_brake(True).state == 'E'


def test_reboot_mid_session_is_detected(link, emulator):
    link.open()
    emulator.reset()  # brown-out: safe state, READY again
    time.sleep(BOOT + 0.05)
    reply = link.query()
    assert link.stats.resets == 1 and reply.state == 'R'


def test_board_without_reset_on_open_is_found_by_ping():
    with ArduinoEmulator(boot_time=BOOT, reset_on_open=False) as emu:
        link = ServoClient(emu.port, reply_timeout=0.05, ready_timeout=0.2)
        time.sleep(BOOT)
        assert link.open() is None and link.is_open
        assert link.set_brake(True).state == 'E'
        link.close()
