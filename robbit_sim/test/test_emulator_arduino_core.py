"""The Arduino emulator's core, pure (bytes and time in, bytes out): boot, grammar, servo frame.

The host link (robbit_control.servo_client) against the emulator over a real pseudo-terminal is
tests/test_emulator_arduino.py: above both packages, which do not import each other.
"""

import pytest

from robbit_sim.emulators.arduino_emulator import ArduinoServoCore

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
