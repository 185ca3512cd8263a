"""The drivers' serial transports over real pseudo-terminals against the device emulators.

- Epos2Transport (motor_driver ``transport: epos2``) in-process on a bare rclpy node: its
  cycle thread writes the latest setpoint, delivers feedback, measures its rate, zeroes the
  current on a drive fault, reports the fault and recovers (also after a hang-up).
- SerialServoLink (brake_trigger ``servo_link: serial``): waits for READY, sends the safe
  width first, never blocks the caller, the latest command wins, recovers from a hang-up.
- motor_driver as its own process with ``transport: epos2``: setpoint -> current on the
  emulator; disconnect -> fault in motor/state, then recovery with 0 mA first.

(In tests/: the driver package and the emulator package do not import each other.)
"""

import time

from epos2_plant import Plant, running_epos2
import pytest
import rclpy
from rclpy.parameter import Parameter

from robbit_control.epos2_transport import Epos2Transport
from robbit_control.serial_servo_link import SerialServoLink
from robbit_sim.emulators.arduino_emulator import ArduinoEmulator
from robbit_sim.emulators.epos2_emulator import Epos2Emulator

FAST_EPOS2 = {
    'timeout': 0.05,
    'retries': 1,
    'resync_delay': 0.02,
    'recovery_period': 0.1,
    'poll_rate': 0.0,
}


def wait_for(predicate, timeout=5.0, what='condition'):
    end = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > end:
            raise AssertionError(f'timed out after {timeout} s waiting for {what}')
        time.sleep(0.005)


@pytest.fixture
def plant():
    return Plant(position=123_456)


@pytest.fixture
def epos2(plant, tmp_path):
    with running_epos2(plant, tmp_path) as emu:
        yield emu


@pytest.fixture
def make_node():
    context = rclpy.Context()
    rclpy.init(context=context)
    nodes = []

    def make(**params):
        overrides = [Parameter(k, value=v) for k, v in params.items()]
        node = rclpy.create_node(
            f'hil_{len(nodes)}', context=context, parameter_overrides=overrides
        )
        nodes.append(node)
        return node

    yield make
    for node in nodes:
        node.destroy_node()
    rclpy.try_shutdown(context=context)


@pytest.fixture
def transport(make_node, epos2):
    samples = []
    node = make_node(port=epos2.port, **FAST_EPOS2)
    tr = Epos2Transport(node, samples.append)
    tr.samples = samples
    yield tr
    tr.close()


# ---------------------------------------------------------------------------- EPOS2


def test_epos2_transport_writes_the_latest_setpoint_and_feeds_back(transport, plant):
    wait_for(lambda: transport.samples, what='a first feedback sample')
    assert transport.fault == ''
    transport.send(850)
    wait_for(lambda: plant.last == 850, what='850 mA on the emulator')
    n = len(transport.samples)
    wait_for(lambda: len(transport.samples) > n + 20, what='more cycles')
    sample = transport.samples[-1]
    assert (sample.position_counts, sample.velocity_rpm) == (123_456, -1500)
    assert sample.current_ma == 850 and sample.statusword & 0x006F == 0x0027
    assert sample.stamp is None  # the node stamps it with its clock
    assert transport.cycle_rate > 50.0


def test_epos2_transport_zeroes_the_current_on_a_drive_fault_and_recovers(transport, plant, epos2):
    transport.send(900)
    wait_for(lambda: plant.last == 900, what='900 mA')
    epos2.trip_fault('over-current')
    wait_for(lambda: 'statusword 0x0108' in transport.fault, what='the fault')
    assert 'zero current written' in transport.fault
    assert 0 in plant.commands[-3:]
    # recovery: fault reset + bring-up (0 mA first), then the setpoint again
    wait_for(lambda: transport.fault == '' and plant.last == 900, what='recovery')
    assert transport.bring_ups == 2 and transport.failures == 1


def test_epos2_transport_recovers_after_a_hangup(transport, plant, epos2):
    transport.send(-400)
    wait_for(lambda: plant.last == -400, what='-400 mA')
    epos2.disconnect(hangup=True)  # the USB adapter pulled
    wait_for(lambda: 'NOT confirmed' in transport.fault, what='the link fault')
    assert transport.cycle_rate == 0.0
    time.sleep(0.3)  # a few failed recovery attempts
    assert 'retrying' in transport.fault
    with plant.lock:
        plant.commands.clear()
    epos2.reconnect()
    wait_for(lambda: transport.fault == '' and plant.last == -400, what='recovery')
    # the drive kept -400 mA while the link was down (no heartbeat); bring-up wrote 0 mA
    # before the setpoint came back
    assert 0 in plant.commands and plant.commands.index(0) < len(plant.commands) - 1


def test_epos2_transport_close_zeroes_the_current(make_node, epos2, plant):
    tr = Epos2Transport(make_node(port=epos2.port, **FAST_EPOS2), lambda s: None)
    tr.send(700)
    wait_for(lambda: plant.last == 700, what='700 mA')
    tr.close()
    assert plant.last == 0 and epos2.statusword & 0x006F != 0x0027  # not operation enabled


def test_epos2_transport_retries_a_missing_port(make_node, tmp_path, plant):
    path = str(tmp_path / 'later')
    tr = Epos2Transport(make_node(port=path, **FAST_EPOS2), lambda s: None)
    emu = Epos2Emulator(plant.on_current_setpoint, plant.feedback, link=path)
    try:
        wait_for(lambda: 'cannot open' in tr.fault, what='the open error')
        emu.start()  # the emulator (or the adapter) appears later
        wait_for(lambda: tr.fault == '' and tr.cycle_rate > 0, what='the late port')
    finally:
        tr.close()
        emu.stop()


# ---------------------------------------------------------------------------- servo

BOOT = 0.1


@pytest.fixture
def arduino(tmp_path):
    pulses = []
    emu = ArduinoEmulator(
        on_pulse=pulses.append, link=str(tmp_path / 'brake'), boot_time=BOOT, frame_period=0.005
    )
    emu.pulses = pulses
    emu.start()
    yield emu
    emu.stop()


@pytest.fixture
def servo(make_node, arduino):
    node = make_node(servo_port=arduino.port, servo_reply_timeout=0.05, servo_reopen_period=0.1)
    link = SerialServoLink(node, 1600, 1500)
    yield link
    link.close()


def test_servo_link_waits_for_ready_then_sends_the_safe_width(servo, arduino):
    assert servo.ready.wait(2.0)
    wait_for(lambda: arduino.output_pulse_us == 1500, what='the released width at the pin')
    assert servo.fault == '' and servo.sent == 1 and 0 < servo.last_rtt < 0.05


def test_servo_command_does_not_block_and_the_latest_wins(servo, arduino):
    start = time.perf_counter()
    for engage in (True, False, True, False, True):  # during the boot: all queued
        servo.command(engage)
    assert time.perf_counter() - start < 0.005  # never waits for the link
    wait_for(lambda: arduino.output_pulse_us == 1600, what='the engaged width')
    assert servo.superseded >= 4  # the safe width and the older commands were dropped
    time.sleep(0.05)
    assert arduino.pulses[-1] == 1600 and servo.sent <= 2


def test_servo_link_recovers_after_a_hangup(servo, arduino):
    assert servo.ready.wait(2.0)
    arduino.disconnect(hangup=True)
    servo.command(True)
    wait_for(lambda: servo.errors >= 1 and 'servo' in servo.fault, what='the link error')
    arduino.reconnect()
    wait_for(lambda: arduino.output_pulse_us == 1600, timeout=5.0, what='engage after reopen')
    assert servo.fault == ''


def test_servo_link_sends_a_queued_release_on_close(make_node, arduino):
    link = SerialServoLink(make_node(servo_port=arduino.port), 1600, 1500)
    assert link.ready.wait(2.0)
    link.command(True)
    link.command(False)
    link.close()
    time.sleep(0.02)
    assert arduino.pulses[-1] == 1500


# ---------------------------------------------------------------------------- node


@pytest.mark.ros
def test_motor_driver_node_over_epos2(ros_processes, test_node, epos2, plant):
    from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data

    from robbit_msgs.msg import EncoderState, MotorCommand, MotorState

    proc = ros_processes(
        'robbit_control',
        'motor_driver',
        ['--ros-args', '-r', '__ns:=/robbit'],
        params={
            'use_sim_time': False,
            'transport': 'epos2',
            'port': epos2.port,
            'timeout': 0.05,
            'retries': 1,
            'resync_delay': 0.02,
            'recovery_period': 1.0,
            'watchdog_timeout': 1.0,
        },
    )
    node = test_node.node
    states, encoders = [], []
    node.create_subscription(MotorState, 'motor/state', states.append, 10)
    node.create_subscription(EncoderState, 'encoder', encoders.append, qos_profile_sensor_data)
    pub = node.create_publisher(
        MotorCommand,
        'motor/torque_setpoint',
        QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE),
    )
    test_node.wait_for_subscribers(pub)
    setpoint = MotorCommand(torque=0.1)  # flywheel side: 0.1 / (0.0534 * 2.4) A
    expected_ma = round(0.1 / (0.0534 * 2.4) * 1000)
    node.create_timer(0.02, lambda: pub.publish(setpoint))

    def healthy():
        return states and states[-1].fault == '' and states[-1].cycle_rate > 50.0

    test_node.spin_until(lambda: abs((plant.last or 0) - expected_ma) <= 1, 10.0, 'current')
    test_node.spin_until(healthy, 5.0, 'a healthy motor/state')
    assert encoders and encoders[-1].counts == 123_456  # the emulator's position, same path
    test_node.spin_until(
        lambda: abs(states[-1].current - expected_ma * 1e-3) < 0.002, 2.0, 'state current'
    )

    # a drive fault: zero current confirmed at once, the fault in motor/state, then recovery
    epos2.trip_fault('over-current')
    test_node.spin_until(lambda: 'statusword 0x0108' in states[-1].fault, 2.0, 'fault')
    assert plant.last == 0 and states[-1].cycle_rate == 0.0
    assert 'zero current written' in states[-1].fault
    test_node.spin_until(healthy, 5.0, 'recovery after the drive fault')
    assert abs(plant.last - expected_ma) <= 1

    # the link lost: fault (zero current not confirmed), then recovery with 0 mA first
    epos2.disconnect(hangup=True)
    test_node.spin_until(lambda: 'NOT confirmed' in states[-1].fault, 2.0, 'link fault')
    with plant.lock:
        plant.commands.clear()
    epos2.reconnect()
    test_node.spin_until(healthy, 5.0, 'recovery after the hang-up')
    assert 0 in plant.commands and abs(plant.last - expected_ma) <= 1
    assert proc.alive()
    assert proc.stop() == 0
    assert plant.last == 0  # zero current on shutdown
    assert 'zero current and shutdown acknowledged' in proc.log_path.read_text()
