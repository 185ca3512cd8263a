"""Brake servo link (robbit_control.servo_link) against the Arduino emulator.

The core is tested pure (bytes and time in, bytes out); the link over a real pseudo-terminal,
where the emulator resets when pyserial opens the port, like an Uno on DTR.  Boot time and
timeouts are shortened to keep the file fast.
"""

import time

import pytest

from robbit_control.servo_link import ServoLink, ServoNackError, ServoTimeoutError
from robbit_sim.emulators.arduino_emulator import ArduinoEmulator, ArduinoServoCore

BOOT = 0.15


def lines(core, now):
    return core.transmit(now).decode().splitlines()


def test_core_boots_to_the_safe_state_and_announces_itself():
    pulses = []
    core = ArduinoServoCore(on_pulse=pulses.append, boot_time=BOOT)
    core.host_opened(10.0)
    core.receive(b'P 1\n', 10.0 + BOOT / 2)  # lost: the bootloader is running
    assert lines(core, 10.0 + BOOT / 2) == []
    assert lines(core, 10.0 + BOOT) == ['READY robbit-brake 1.0 1000 2000']
    assert core.stats.lost_during_boot == 4
    core.transmit(10.0 + BOOT + 0.02)
    assert pulses[-1] == 1100 and core.state == 'R'


def test_core_grammar_and_servo_frame_timing():
    pulses = []
    core = ArduinoServoCore(on_pulse=pulses.append, boot_time=0.0, loop_latency=0.0)
    core.transmit(1.0)
    core.receive(b'B 5 1\r\nW 6 2500\nW 7 1500\n', 1.0055)  # millis() since boot at 0
    assert lines(core, 1.0055) == ['OK 5 E 1900 1005', 'OK 6 U 2000 1005', 'OK 7 U 1500 1005']
    assert pulses[-1] == 1100  # the servo frame has not come yet
    core.transmit(1.02)
    assert pulses[-1] == 1500  # only the last width of the frame
    core.receive(b'X 8\nB 9 3\nhello\n' + b'Q' * 40 + b'\nQ 10\n', 1.0305)
    assert lines(core, 1.0305) == [
        'ERR 8 BADCMD',
        'ERR 9 BADARG',
        'ERR - BADSEQ',
        'ERR - OVERFLOW',
        'OK 10 U 1500 1030',
    ]


def test_servo_model_is_rate_limited():
    core = ArduinoServoCore(boot_time=0.0)
    core.transmit(0.0)  # boots released: 1100 us = 18 deg
    core.receive(b'W 1 2000\n', 5.005)
    core.transmit(5.03)  # takes effect at the 5.02 s frame
    angle = core.servo.angle
    assert angle(5.02) == pytest.approx(18.0)
    assert angle(5.02 + 0.19) == pytest.approx(78.0, abs=0.1)  # 60 deg in 0.19 s
    assert angle(10.0) == pytest.approx(180.0)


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
    servo = ServoLink(emulator.port, reply_timeout=0.05, retries=2, ready_timeout=1.0)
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
        link = ServoLink(emu.port, reply_timeout=0.05, ready_timeout=0.2)
        time.sleep(BOOT)
        assert link.open() is None and link.is_open
        assert link.set_brake(True).state == 'E'
        link.close()
