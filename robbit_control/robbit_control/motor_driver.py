"""motor_driver: flywheel torque setpoints in, motor current out; encoder and state back.

Subscribes ``motor/torque_setpoint`` (MotorCommand, N·m flywheel side), commands the motor
current through a :class:`~robbit_control.transports.MotorTransport` (``topic``:
``hw/motor/command`` in mA), and turns every feedback sample into ``encoder`` (EncoderState,
SI flywheel side, relative to the body, stamped with the sample's stamp) and, at
``state_rate``, ``motor/state``. All decisions (conversion, limits, NaN rejection, sim-time
watchdog) are in the ROS-free :mod:`robbit_control.motor`.

The current goes to the transport when it changes and otherwise every ``command_heartbeat`` s
of sim time (:mod:`robbit_common.heartbeat`); ``command_heartbeat: 0`` forwards every
setpoint (lockstep pacing: the sim waits for a command answering each sample).
"""

from __future__ import annotations

import time

from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from std_msgs.msg import Bool

from robbit_common.diagnostics import ERROR, OK, WARN
from robbit_common.heartbeat import ChangeOrHeartbeat
from robbit_common.params import RobbitNode, check_choices, declare, pending
from robbit_common.published import CountedPublishers
from robbit_common.qos import contract_qos
from robbit_common.robot import COUNTS_PER_REVOLUTION, GEAR_RATIO, TORQUE_CONSTANT
from robbit_common.sched_gap import GapWatch
from robbit_control.driver_main import run_driver, safe_steps
from robbit_control.links import unused_parameters
from robbit_control.motor import (
    TORQUE_REFERENCES,
    MotorController,
    MotorLimits,
    MotorModel,
    StallWatch,
    flywheel_torque,
)
from robbit_control.transports import (
    MOTOR_TRANSPORT_PARAMETERS,
    MOTOR_TRANSPORTS,
    MotorFeedback,
    make_motor_transport,
)
from robbit_msgs.msg import EncoderState, MotorCommand, MotorState

STATUSWORD_FAULT = 0x0008  # CiA 402 statusword bit 3


NODE_NAME = 'motor_driver'
WATCHDOG_TIMEOUT = 0.05  # [s, sim time] the setpoint watchdog (also brake_trigger's budget)
COMMAND_HEARTBEAT = 0.02  # [s, sim time]
WALL_CHECK_PERIOD = 0.1  # s of wall time between two checks of the wall-time watchdog


class MotorDriver(CountedPublishers, RobbitNode):
    def __init__(self) -> None:
        super().__init__(NODE_NAME)
        self.add_on_set_parameters_callback(self._validate_parameters)
        self._declare_parameters()
        self.controller = MotorController(
            self._model(), self._limits(), self.get_parameter('watchdog_timeout').value
        )
        self._current_a = 0.0
        self._device_fault = ''
        self._command_due = ChangeOrHeartbeat(self.get_parameter('command_heartbeat').value)
        self._encoder = EncoderState()
        self.encoder_pub = self.create_publisher(EncoderState, 'encoder', qos_profile_sensor_data)
        self.state_pub = self.create_publisher(MotorState, 'motor/state', 10)
        kind = self.get_parameter('transport').value
        self.accept_unused_parameters(unused_parameters(MOTOR_TRANSPORT_PARAMETERS, kind))
        self.transport = make_motor_transport(kind, self, self._on_feedback)
        self.create_subscription(
            MotorCommand,
            'motor/torque_setpoint',
            self._on_setpoint,
            # every setpoint in order (depth 1 could replace one not yet taken)
            QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE),
        )
        # Both timers run on the node clock: sim time when use_sim_time is true.
        self.create_timer(1.0 / self.get_parameter('state_rate').value, self._publish_state)
        self.create_timer(0.005, self._check_watchdog)
        # The sim-time timer above stops with the clock: a wall-clock one beside it (10 Hz)
        # checks that the sim time of the last setpoint still moves.
        self._tripped_clock = None  # sim time at the last wall-time trip
        self._clock_at_check = None  # sim time at the last wall-time check
        self._wall_watch = StallWatch(self.get_parameter('watchdog_wall_timeout').value)
        self.create_timer(
            WALL_CHECK_PERIOD,
            self._check_wall_watchdog,
            clock=Clock(clock_type=ClockType.STEADY_TIME),
        )
        # A paused sim stops the clock on purpose (its ~/pause): the wall-time watchdog holds
        # while sim/paused says so and its publisher is there (docs/sim.md)
        self._sim_paused = False
        self._paused_sub = self.create_subscription(
            Bool, 'sim/paused', self._on_sim_paused, contract_qos('sim/paused', 1)
        )
        self.add_post_set_parameters_callback(self._apply_parameters)
        # counters on /diagnostics: the stack's health line reads them (not the log)
        self.trips = {'watchdog': 0, 'wall_watchdog': 0}
        self.gaps = GapWatch().start()
        report = self.start_diagnostics()
        report.add_values(lambda: {f'trips {kind}': n for kind, n in self.trips.items()})
        report.add_values(self.gaps.values)
        report.add_values(lambda: {'transport cycle rate [Hz]': self.transport.cycle_rate})
        report.set_status(self._report_status)
        self.get_logger().info(
            f'transport {self.get_parameter("transport").value}, gear {self._model().gear_ratio}, '
            f'k_T {self._model().torque_constant} N*m/A, limits '
            f'{self._limits().torque_limit} N*m / {self._limits().current_limit} A, watchdog '
            f'{self.controller.watchdog.timeout} s (wall {self._wall_watch.timeout:g} s)'
        )

    # ------------------------------------------------------------------ parameters
    def _declare_parameters(self) -> None:
        declare(
            self,
            'transport',
            'topic',
            'motor controller link',
            read_only=True,
            choices=tuple(MOTOR_TRANSPORTS),
        )
        declare(
            self,
            'gear_ratio',
            GEAR_RATIO,
            'motor turns per flywheel turn',
            low=0.1,
            high=100.0,
            read_only=True,
        )
        declare(
            self,
            'torque_constant',
            TORQUE_CONSTANT,
            'motor torque constant k_T [N*m/A], motor side',
            low=1e-4,
            high=10.0,
            read_only=True,
        )
        declare(
            self,
            'counts_per_revolution',
            COUNTS_PER_REVOLUTION,
            'encoder counts per motor revolution (quadrature)',
            low=1,
            high=10_000_000,
            read_only=True,
        )
        declare(
            self,
            'motor_direction',
            1,
            '+1 if positive current spins the flywheel up in +phi, -1 if wired reversed',
            low=-1,
            high=1,
            read_only=True,
        )
        declare(
            self,
            'torque_reference',
            'motor',
            'side of the gear torque_limit is given on',
            choices=TORQUE_REFERENCES,
        )
        declare(
            self,
            'torque_limit',
            0.5,
            'bound on |torque| [N*m] (side: torque_reference)',
            low=0.0,
            high=20.0,
        )
        declare(
            self,
            'current_limit',
            5.0,
            'bound on |motor current| [A] (EPOS2 24/5: 5 A)',
            low=0.0,
            high=50.0,
        )
        declare(
            self,
            'watchdog_timeout',
            WATCHDOG_TIMEOUT,
            'zero current when no valid setpoint came for this long [s, sim time]',
            low=0.001,
            high=10.0,
        )
        declare(
            self,
            'watchdog_wall_timeout',
            0.5,
            'zero current when the sim time of the last valid setpoint has not moved for this '
            'long [s, wall time]: the clock or the setpoint stream stopped; 0: off (lockstep)',
            low=0.0,
            high=60.0,
        )
        declare(
            self,
            'command_heartbeat',
            COMMAND_HEARTBEAT,
            'send the motor current when it changes and at least this often [s, sim time], '
            'below watchdog_timeout; 0: for every setpoint (lockstep)',
            low=0.0,
            high=1.0,
        )
        declare(
            self,
            'state_rate',
            100.0,
            'motor/state publication rate [Hz, sim time]',
            low=1.0,
            high=1000.0,
            read_only=True,
        )

    def _validate_parameters(self, params) -> SetParametersResult:
        result = check_choices(
            params, {'transport': tuple(MOTOR_TRANSPORTS), 'torque_reference': TORQUE_REFERENCES}
        )
        if not result.successful:
            return result
        if pending(self, params, 'motor_direction') == 0:
            return SetParametersResult(successful=False, reason='motor_direction must be +1 or -1')
        # the same rule at start-up and at run time: a heartbeat at or past the watchdog
        # timeout trips the watchdog between two heartbeats (the drive's current then drops)
        heartbeat = pending(self, params, 'command_heartbeat')
        timeout = pending(self, params, 'watchdog_timeout')
        if heartbeat is not None and timeout is not None and heartbeat >= timeout:
            return SetParametersResult(
                successful=False,
                reason=f'command_heartbeat {heartbeat:g} s must stay below watchdog_timeout '
                f'{timeout:g} s',
            )
        return SetParametersResult(successful=True)

    def _model(self) -> MotorModel:
        value = self.get_parameter
        return MotorModel(
            gear_ratio=value('gear_ratio').value,
            torque_constant=value('torque_constant').value,
            counts_per_revolution=value('counts_per_revolution').value,
            direction=value('motor_direction').value,
        )

    def _limits(self) -> MotorLimits:
        value = self.get_parameter
        return MotorLimits(
            torque_limit=abs(
                flywheel_torque(
                    value('torque_limit').value,
                    value('torque_reference').value,
                    value('gear_ratio').value,
                )
            ),
            current_limit=value('current_limit').value,
        )

    def _apply_parameters(self, params) -> None:
        self.controller.limits = self._limits()
        self.controller.watchdog.timeout = self.get_parameter('watchdog_timeout').value
        self._wall_watch.timeout = self.get_parameter('watchdog_wall_timeout').value
        self._command_due.heartbeat = self.get_parameter('command_heartbeat').value

    # ------------------------------------------------------------------ data path
    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _on_setpoint(self, msg: MotorCommand) -> None:
        controller = self.controller
        was_tripped = controller.watchdog_tripped
        now = self._now()
        if self._wall_watch.tripped and not self._clock_moved(now):
            return  # the clock is still stopped: zero current holds
        command = controller.on_setpoint(now, msg.torque)
        # The setpoint's stamp (the encoder sample it answers) travels on: end-to-end tracing.
        stamp = msg.header.stamp
        t = stamp.sec + stamp.nanosec * 1e-9 or now  # the sample's time: finer than /clock
        if self._command_due.offer(command.current_ma, t):
            self.transport.send(command.current_ma, msg.header.stamp)
        if command.error:
            self.get_logger().error(command.error, throttle_duration_sec=1.0)
        elif command.limited:
            self.get_logger().warning(
                f'setpoint {msg.torque:g} N*m clamped by the {command.limited}',
                throttle_duration_sec=1.0,
            )
        if was_tripped and not controller.watchdog_tripped:
            self.get_logger().info('watchdog recovered: setpoints are back')

    def _on_feedback(self, sample: MotorFeedback) -> None:
        if not self.gaps.armed:
            self.gaps.arm()  # the run's scheduling gaps, from its first sample
        model = self.controller.model
        encoder = self._encoder
        if sample.stamp is not None:
            encoder.header.stamp = sample.stamp
        else:
            encoder.header.stamp = self.get_clock().now().to_msg()
        encoder.counts = sample.position_counts
        encoder.position = model.flywheel_position(sample.position_counts)
        encoder.velocity = model.flywheel_velocity(sample.velocity_rpm)
        self.encoder_pub.publish(encoder)
        self._current_a = sample.current_ma * 1e-3
        self._device_fault = (
            f'controller fault (statusword 0x{sample.statusword:04X})'
            if sample.statusword & STATUSWORD_FAULT
            else ''
        )

    def _check_watchdog(self) -> None:
        now = self._now()
        command = self.controller.on_tick(now)
        if command is not None:
            self.trips['watchdog'] += 1
            # the reason first: whoever sees the zero current can already read why
            self.get_logger().error(command.error)
            self._command_due.offer(command.current_ma, now)
            self.transport.send(command.current_ma)

    def _clock_moved(self, now: float) -> bool:
        """After a wall-time trip: has the sim clock moved since? (Then setpoints count again.)"""
        if self._tripped_clock is None:  # the sim-time watchdog had tripped: it recovers
            self._wall_watch.tripped = False
            return True
        if now == self._tripped_clock:
            return False
        self._wall_watch.tripped = False
        self._tripped_clock = None
        self.get_logger().info(f'wall-time watchdog: the sim clock moves again (t={now:.3f} s)')
        return True

    def _on_sim_paused(self, msg: Bool) -> None:
        self._sim_paused = bool(msg.data)

    def _check_wall_watchdog(self) -> None:
        watch = self._wall_watch
        clock = self._now()
        if self._sim_paused and self._paused_sub.get_publisher_count():
            watch.hold(time.monotonic())  # sim time stands still on purpose
            self._clock_at_check = clock
            return
        clock_stopped = clock == self._clock_at_check  # not moved in the last 0.1 s of wall time
        self._clock_at_check = clock
        if not watch.check(self.controller.watchdog.last_feed, time.monotonic()):
            return
        if self.controller.watchdog_tripped:
            return  # the sim-time watchdog saw the setpoints stop: zero already, said already
        self._tripped_clock = clock
        stopped = 'the sim clock' if clock_stopped else 'the torque setpoints'
        self.trips['wall_watchdog'] += 1
        command = self.controller.trip(
            f'wall-time watchdog: {stopped} stopped ({watch.timeout:g} s of wall time without a '
            f'new setpoint, sim time {clock:.3f} s): zero current'
        )
        self.get_logger().error(command.error)
        self._command_due.offer(command.current_ma, clock)
        self.transport.send(command.current_ma)

    def _report_status(self):
        fault = '; '.join(
            f for f in (self.controller.fault, self._device_fault, self.transport.fault) if f
        )
        if fault:
            return ERROR, fault
        if self.controller.watchdog_tripped:
            return WARN, 'watchdog tripped: zero current until setpoints are back'
        return OK, 'running'

    def _publish_state(self) -> None:
        controller = self.controller
        msg = MotorState()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.torque_setpoint = controller.torque_setpoint
        msg.torque_applied = controller.command.torque_applied
        msg.current = self._current_a
        msg.enabled = controller.enabled
        msg.watchdog_tripped = controller.watchdog_tripped
        msg.fault = '; '.join(
            f for f in (controller.fault, self._device_fault, self.transport.fault) if f
        )
        msg.cycle_rate = self.transport.cycle_rate
        self.state_pub.publish(msg)

    def stop(self) -> None:
        """Zero current before the node goes (shutdown, Ctrl-C, SIGTERM, external shutdown).

        Each step on its own: when the ROS context is already gone the topic transport cannot
        publish any more, but a serial transport must still write 0 mA to the drive.
        """
        self.gaps.disarm()  # going: waits for acknowledgements are not scheduling gaps
        safe_steps(self, self.controller.stop, self.transport.close)
        self.get_logger().info('zero current commanded on shutdown')


def main(args=None) -> None:
    run_driver(MotorDriver, NODE_NAME, args)


if __name__ == '__main__':
    main()
