"""Device emulator nodes: the EPOS2 and the brake servo's Arduino on pseudo-terminals.

For hardware-in-the-loop runs without the hardware (`stack --hardware emulated`). Each node
serves its device's serial protocol on a pty (robbit_sim.emulators) and bridges it to the
sim's device-unit topics, so the sim itself is unchanged:

- `epos2_emulator`: the current setpoint the host writes over the EPOS2 protocol goes to
  hw/motor/command; the host's feedback reads are served from the latest hw/motor/feedback.
- `servo_emulator`: the pulse width the emulated Arduino puts on the servo pin goes to
  hw/servo/command.

`link_path` (parameter) is a stable symlink to the pty, the port name the drivers open.
Lockstep pacing does not apply here: the serial drivers run at their own cycle rate, so use
realtime pacing.
"""

from __future__ import annotations

import threading

from rcl_interfaces.msg import ParameterDescriptor
import rclpy

from robbit_common import params as robbit_params
from robbit_common.params import RobbitNode
from robbit_common.polled import PolledGroup, never_dispatched, take_all
from robbit_common.published import CountedPublishers
from robbit_common.qos import contract_qos
from robbit_common.sched_gap import GapWatch
from robbit_msgs.msg import HwMotorCommand, HwMotorFeedback, HwServoCommand
from robbit_sim.emulators import arduino_emulator, epos2_emulator


class _EmulatorNode(CountedPublishers, RobbitNode):
    def __init__(self, name: str):
        super().__init__(name)
        self.declare_parameter(
            'link_path',
            '',
            ParameterDescriptor(
                description='symlink created to the pty (the port the driver opens); '
                'empty: only the /dev/pts path is logged',
                read_only=True,
            ),
        )
        self.link_path = self.get_parameter('link_path').value or None
        self.gaps = GapWatch().start()  # on the control path: its scheduling gaps, reported

    def _started(self, device: str, port: str):
        self.get_logger().info(f'{device} emulator serving {port}')
        report = self.start_diagnostics()  # its counters on /diagnostics
        report.add_values(self.gaps.values)
        return report


class Epos2EmulatorNode(_EmulatorNode):
    """EPOS2 over serial <-> hw/motor/command and hw/motor/feedback."""

    def __init__(self):
        super().__init__('epos2_emulator')
        self.declare_parameter(
            'framing',
            'rs232_v1',
            ParameterDescriptor(description='rs232_v1 or usb_v2', read_only=True),
        )
        self.declare_parameter(
            'processing_delay',
            0.0005,
            ParameterDescriptor(description='drive answer delay per frame [s]', read_only=True),
        )
        self.declare_parameter(
            'baud',
            115200,
            ParameterDescriptor(
                description="the drive's answers take their wire time at this rate, 8N1 "
                '[bit/s] (RS232 115200, as motor_driver; usb_v2: 1000000); 0: as fast as the '
                "pty goes (about twice the real link's cycles/s)",
                read_only=True,
            ),
        )
        self._lock = threading.Lock()
        self._feedback = (0, 0, 0)
        self._stamp = None  # header stamp (sim time) of the latest feedback
        self._command_pub = self.create_publisher(
            HwMotorCommand, 'hw/motor/command', contract_qos('hw/motor/command', 1)
        )
        # The drive answers with the newest sample when the host reads it (~300 reads/s at the
        # link's ~100 cycles/s), so the 1 kHz feedback is not dispatched: the emulator thread
        # takes the newest one itself (a PolledGroup, depth 1). A callback per sample cost this
        # process ~0.15 core and held the GIL against the emulator thread's serial answers.
        self._feedback_sub = self.create_subscription(
            HwMotorFeedback,
            'hw/motor/feedback',
            never_dispatched,
            contract_qos('hw/motor/feedback', 1),
            callback_group=PolledGroup(),
        )
        self.emulator = epos2_emulator.Epos2Emulator(
            on_current_setpoint=self._on_current,
            feedback=self._read_feedback,
            link=self.link_path,
            framing_name=self.get_parameter('framing').value,
            processing_delay=self.get_parameter('processing_delay').value,
            baud=self.get_parameter('baud').value or None,
        )
        report = self._started('EPOS2', self.emulator.start())
        report.add_values(self._link_values)

    def _link_values(self) -> dict:
        with self.emulator.server.lock:
            stats = self.emulator.core.stats
            return {
                'frames ok': stats.frames_ok,
                'rx crc errors': stats.rx_crc_errors,
                'host nacks': stats.host_nacks,
                'frame timeouts': stats.frame_timeouts,
                'answer timeouts': stats.answer_timeouts,
                'resyncs': stats.resyncs,
            }

    def _read_feedback(self):  # emulator thread: the newest sample, taken now
        with self._lock:
            taken = 0
            for msg in take_all(self._feedback_sub):
                self._feedback = (msg.position_counts, msg.velocity_rpm, msg.current_ma)
                self._stamp = msg.header.stamp
                taken += 1
            if taken:
                self.count_received(self._feedback_sub.topic_name, taken)
                if not self.gaps.armed:
                    self.gaps.arm()  # the run's scheduling gaps, from the sim's first sample
            return self._feedback

    def _on_current(self, current_ma: int):  # emulator thread
        msg = HwMotorCommand()
        # Sim time of the sample the drive last served: commands line up with the sim's
        # clock in the bag without this node subscribing to the 1 kHz /clock.
        with self._lock:
            stamp = self._stamp
        msg.header.stamp = stamp if stamp is not None else self.get_clock().now().to_msg()
        msg.current_ma = int(current_ma)
        self._command_pub.publish(msg)

    def destroy_node(self):
        self.gaps.disarm()
        self.emulator.stop()
        return super().destroy_node()


class ServoEmulatorNode(_EmulatorNode):
    """The brake servo's Arduino over serial -> hw/servo/command."""

    def __init__(self):
        super().__init__('servo_emulator')
        self._pub = self.create_publisher(
            HwServoCommand, 'hw/servo/command', contract_qos('hw/servo/command', 1)
        )
        self.emulator = arduino_emulator.ArduinoEmulator(
            on_pulse=self._on_pulse, link=self.link_path
        )
        self._started('Arduino servo', self.emulator.start())
        self.gaps.arm()

    def _on_pulse(self, pulse_us: int):  # emulator thread
        msg = HwServoCommand()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.pulse_us = int(pulse_us)
        self._pub.publish(msg)

    def destroy_node(self):
        self.gaps.disarm()
        self.emulator.stop()
        return super().destroy_node()


def _run(node_class, name: str, args=None):
    robbit_params.run_node(
        name,
        node_class,
        lambda node, _: rclpy.spin(node),
        args,
        errors=(OSError,),
        own_signals=False,
    )


def epos2_main(args=None):
    _run(Epos2EmulatorNode, 'epos2_emulator', args)


def servo_main(args=None):
    _run(ServoEmulatorNode, 'servo_emulator', args)
