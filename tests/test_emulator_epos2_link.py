"""Driver (robbit_control.epos2) against the EPOS2 emulator over a real pseudo-terminal.

pyserial opens the pty slave exactly as it would open /dev/ttyUSB0.  Timeouts are short
(the emulator answers in well under a millisecond); every injected fault must be detected,
retried, or end in zero current with a clear message, and the link must recover after a
disconnect.  (In tests/: the driver package and the emulator package do not import each other.)
"""

import time

from epos2_plant import Plant, running_epos2
import pytest

from robbit_control.epos2 import (
    Epos2Client,
    Epos2CrcError,
    Epos2Device,
    Epos2LinkError,
    Epos2NackError,
    Epos2StateError,
    Epos2TimeoutError,
)
from robbit_protocols.epos2 import objects as od
from robbit_sim.emulators.epos2_emulator import Epos2Emulator

TIMEOUT = 0.05


@pytest.fixture
def plant():
    return Plant()


@pytest.fixture
def emulator(plant, tmp_path):
    with running_epos2(plant, tmp_path) as emu:
        yield emu


@pytest.fixture
def device(emulator):
    client = Epos2Client(emulator.port, timeout=TIMEOUT, retries=2, resync_delay=0.03)
    dev = Epos2Device(client, max_current_ma=3000, state_timeout=0.3)
    yield dev
    dev.close()


def test_bring_up_reaches_operation_enabled_in_current_mode(device, emulator, plant):
    device.bring_up()
    assert device.enabled and device.fault == ''
    assert od.device_state(emulator.statusword) == od.OPERATION_ENABLED
    assert device.client.read_object(od.MODES_OF_OPERATION_DISPLAY) == od.MODE_CURRENT
    assert plant.commands[-1] == 0


def test_fault_is_reset_during_bring_up(device, emulator):
    emulator.trip_fault()
    device.bring_up()
    assert od.device_state(emulator.statusword) == od.OPERATION_ENABLED


def test_setpoints_and_feedback_round_trip(device, emulator, plant):
    device.bring_up()
    for setpoint in (500, -500, 1234, 0, 99_999):
        feedback = device.cycle(setpoint)
        applied = min(setpoint, device.max_current_ma)
        assert plant.commands[-1] == applied == emulator.effective_current_ma
        assert feedback == (plant.position, plant.velocity, applied, 0x0137)
    plant.position = -(2**31) - 5  # 0x6064 is INT32: it wraps
    assert device.cycle(0).position_counts == 2**31 - 5
    assert device.cycle_rate > 0


def test_shutdown_writes_zero_current_and_disables(device, emulator, plant):
    device.bring_up()
    device.cycle(800)
    assert device.shutdown()
    assert plant.commands[-1] == 0
    assert od.device_state(emulator.statusword) == od.READY_TO_SWITCH_ON


@pytest.mark.parametrize(
    ('inject', 'counter'),
    [
        (lambda emu: emu.crc_error(), 'crc_errors'),
        (lambda emu: emu.f_reply(stage='end'), 'nacks'),
        (lambda emu: emu.f_reply(stage='ready'), 'nacks'),
        (lambda emu: emu.drop_bytes(1, 'tx'), 'timeouts'),
        (lambda emu: emu.drop_bytes(2, 'rx', skip=3), 'timeouts'),
        (lambda emu: emu.delay(3 * TIMEOUT), 'timeouts'),
    ],
    ids=['crc_error', 'f_end', 'f_ready', 'drop_tx', 'drop_rx', 'delay'],
)
def test_single_faults_are_detected_and_retried(device, emulator, plant, inject, counter):
    device.bring_up()
    device.cycle(100)
    inject(emulator)
    feedback = device.cycle(200)  # the cycle still succeeds
    assert getattr(device.client.stats, counter) == 1
    assert device.client.stats.retries == 1
    assert feedback.current_ma == 200 and device.enabled and device.fault == ''


@pytest.mark.parametrize(
    ('inject', 'error', 'words'),
    [
        (lambda emu: emu.crc_error(3), Epos2CrcError, 'CRC'),
        (lambda emu: emu.f_reply(3, stage='end'), Epos2NackError, 'CRC error at the EPOS2'),
        (lambda emu: emu.delay(3 * TIMEOUT, 3), Epos2TimeoutError, 'within 50 ms'),
    ],
    ids=['crc_error', 'f_reply', 'delay'],
)
def test_persistent_faults_end_in_zero_current_with_a_clear_error(
    device, emulator, plant, inject, error, words
):
    device.bring_up()
    device.cycle(900)
    inject(emulator)
    with pytest.raises(error, match=words) as info:
        device.cycle(900)
    assert 'after 3 attempts' in str(info.value)
    assert not device.enabled and words in device.fault
    # the three faults used up the cycle's tries; the zero-current write then gets through
    assert 'zero current written' in device.fault and plant.commands[-1] == 0
    with pytest.raises(Epos2StateError):
        device.cycle(900)  # stays off until recovered


def test_zero_current_is_written_when_the_drive_faults(device, emulator, plant):
    device.bring_up()
    device.cycle(900)
    emulator.trip_fault('over-current')
    with pytest.raises(Epos2StateError, match='statusword 0x0108'):
        device.cycle(900)
    assert 'zero current written' in device.fault and plant.commands[-1] == 0
    device.recover()
    assert device.cycle(300).current_ma == 300


def test_silent_disconnect_times_out_then_recovers(device, emulator, plant):
    device.bring_up()
    device.cycle(700)
    emulator.disconnect()  # cable pulled: silence
    with pytest.raises(Epos2TimeoutError):
        device.cycle(700)
    assert 'zero current NOT confirmed' in device.fault
    emulator.reconnect()
    device.recover()  # bring-up writes 0 mA first
    assert 0 in plant.commands[-3:]
    assert device.cycle(400).current_ma == 400


def test_hangup_is_a_link_error_and_reopen_recovers(device, emulator, plant):
    device.bring_up()
    device.cycle(700)
    emulator.disconnect(hangup=True)  # USB adapter unplugged
    with pytest.raises(Epos2LinkError, match='lost'):
        device.cycle(700)
    assert not device.client.is_open and 'NOT confirmed' in device.fault
    with pytest.raises(Epos2LinkError):
        device.recover()  # still unplugged
    emulator.reconnect()  # a new pty behind the same link path
    device.recover()
    assert device.enabled and device.cycle(-250).current_ma == -250


def test_usb_v2_framing_over_the_pty(plant):
    with Epos2Emulator(plant.on_current_setpoint, plant.feedback, framing_name='usb_v2') as emu:
        client = Epos2Client(emu.port, framing_name='usb_v2', timeout=TIMEOUT, resync_delay=0.01)
        with Epos2Device(client) as dev:
            assert dev.cycle(321) == (plant.position, plant.velocity, 321, 0x0137)
            emu.crc_error()
            dev.cycle(5)
            assert client.stats.crc_errors == 1


def test_transaction_latency_is_recorded(device):
    device.bring_up()
    start = time.perf_counter()
    device.cycle(0)
    assert 0 < device.client.last_latency < time.perf_counter() - start
