"""brake_trigger: the momentum-stored-impulse cycle on the encoder stream (paper II-C, V).

At every ``encoder`` sample the ROS-free cycle decides the torque setpoint
(``motor/torque_setpoint``) and the brake level; a brake change goes out first
through the servo link (``hw/servo/command`` pulse width) and on ``brake/command``, and each
trigger is published as a BrakeEvent on ``brake/events`` (transient local). Every output
carries the stamp of the encoder sample that caused it, so a trace can follow a sample through
the graph. ``trigger: compensated`` (default,
:class:`~robbit_control.lock_prediction.CompensatedCycle`) sends the brake command ahead of
the torque cut so that the impulse at the servo's lock is dzeta_lim; ``trigger: plain`` is
the paper's trigger (:class:`~robbit_control.msi.MsiCycle`: brake and torque cut on the first
sample at the limit).

The setpoint goes out when it changes and otherwise every ``setpoint_heartbeat`` s of sim time
(:mod:`robbit_common.heartbeat`), so motor_driver's watchdog sees a live stream at a fraction of
the encoder rate; ``setpoint_heartbeat: 0`` answers every sample (lockstep pacing needs that).

Safety: when no encoder sample came for ``encoder_timeout`` (sim time), or the sim time of the
last sample has not moved for ``encoder_wall_timeout`` of wall time (the clock stopped), the
torque goes to zero and the brake to ``stale_brake`` (default release: with no speed reading a
lock would throw an unknown impulse) until samples return; the cycle then restarts with a fresh
stance (discharging first when the flywheel is already past the trigger speed: msi.py).
``~/enable`` (std_srvs/SetBool) stops and restarts the cycle.
"""

from __future__ import annotations

import time

from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.parameter import Parameter
from std_msgs.msg import Bool
from std_srvs.srv import SetBool

from robbit_common import robot
from robbit_common.diagnostics import OK, WARN
from robbit_common.heartbeat import ChangeOrHeartbeat
from robbit_common.params import RobbitNode, check_choices, declare, pending
from robbit_common.polled import SAMPLE_READER_QOS
from robbit_common.published import CountedPublishers
from robbit_common.qos import contract_qos
from robbit_common.sched_gap import GapWatch
from robbit_control.brake_logic import BrakeLogic
from robbit_control.driver_main import run_driver, safe_steps, stamp_after
from robbit_control.links import (
    PULSE_MAX_US,
    PULSE_MIN_US,
    SERVO_LINK_PARAMETERS,
    SERVO_LINKS,
    make_servo_link,
    unused_parameters,
)
from robbit_control.lock_prediction import TRIGGERS, CompensationParams, make_cycle
from robbit_control.motor import TORQUE_REFERENCES, StallWatch, flywheel_torque
from robbit_control.msi import MsiParams, impulse_gain
from robbit_msgs.msg import BrakeCommand, BrakeEvent, EncoderState, MotorCommand

STALE_BRAKE_STATES = ('release', 'engage')
SETPOINT_HEARTBEAT = 0.02  # [s, sim time]
MAX_ENCODER_TIMEOUT = 0.5  # [s, sim time]
MIN_PULSE_SEPARATION_US = 20
# The contract's QoS (reliable); the writer keeps 100 samples until every reader acked them, so
# a reader that takes in batches (the recorder) gets every command even at 1 kHz (lockstep).
SETPOINT_QOS = contract_qos('motor/torque_setpoint', 100)
BRAKE_QOS = contract_qos('brake/command', 100)
EVENT_QOS = contract_qos('brake/events', 100)
CYCLE_PARAMETERS = frozenset(
    (
        'torque',
        'impulse_limit',
        'hold_time',
        'release_delay',
        'inertia_body',
        'inertia_flywheel',
        'torque_reference',
        'gear_ratio',
    )
)
# The compensated trigger's servo and sensing timing (CompensationParams fields).
COMPENSATION_PARAMETERS = (
    'servo_travel_time',
    'servo_frame_period',
    'servo_latency',
    'encoder_delay',
    'torque_delay',
    'ramp_window',
)


def _stamp_seconds(stamp) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


NODE_NAME = 'brake_trigger'


class BrakeTrigger(CountedPublishers, RobbitNode):
    def __init__(self) -> None:
        super().__init__(NODE_NAME)
        self.add_on_set_parameters_callback(self._validate_parameters)
        self._declare_parameters()
        self.logic = BrakeLogic(
            make_cycle(
                self.get_parameter('trigger').value, self._msi_params(), self._compensation()
            ),
            bool(self.get_parameter('enabled').value),
        )
        self._setpoint = MotorCommand()
        self._brake_msg = BrakeCommand()
        self._setpoint_due = ChangeOrHeartbeat(self.get_parameter('setpoint_heartbeat').value)
        self._missed_seen = 0  # missed locks already logged

        self.torque_pub = self.create_publisher(
            MotorCommand, 'motor/torque_setpoint', SETPOINT_QOS
        )
        self.brake_pub = self.create_publisher(BrakeCommand, 'brake/command', BRAKE_QOS)
        self.event_pub = self.create_publisher(BrakeEvent, 'brake/events', EVENT_QOS)
        value = self.get_parameter
        self.accept_unused_parameters(
            unused_parameters(SERVO_LINK_PARAMETERS, value('servo_link').value)
        )
        self.servo = make_servo_link(
            value('servo_link').value,
            self,
            value('servo_engage_us').value,
            value('servo_release_us').value,
        )
        self.create_subscription(EncoderState, 'encoder', self._on_encoder, SAMPLE_READER_QOS)
        self.create_service(SetBool, '~/enable', self._on_enable)
        # Staleness in sim time: a node-clock timer (DDS deadlines count wall time).
        self._encoder_timer = self._encoder_check_timer(value('encoder_timeout').value)
        # ... and in wall time, which still runs when the clock stops (10 Hz, no per-sample work)
        self._wall_watch = StallWatch(value('encoder_wall_timeout').value)
        self.create_timer(
            0.1, self._check_encoder_wall, clock=Clock(clock_type=ClockType.STEADY_TIME)
        )
        # ... except while the sim is paused (its ~/pause stops the clock on purpose)
        self._sim_paused = False
        self._paused_sub = self.create_subscription(
            Bool, 'sim/paused', self._on_sim_paused, contract_qos('sim/paused', 1)
        )
        self.add_post_set_parameters_callback(self._apply_parameters)
        # counters on /diagnostics: the stack's health line reads them (not the log)
        self.stale_trips = 0
        self.brakes = 0
        self.gaps = GapWatch().start()
        report = self.start_diagnostics()
        report.add_values(self._report_values)
        report.add_values(self.gaps.values)
        report.set_status(self._report_status)
        p = self.logic.cycle.params
        self.get_logger().info(
            f'{value("trigger").value} trigger, T {float(p.torque):g} N*m (flywheel), impulse '
            f'limit {float(p.impulse_limit):g} N*m*s (at {float(p.trigger_speed):.2f} rad/s), '
            f'hold {p.hold_time:g} s, release '
            f'after {p.release_delay:g} s, servo {value("servo_link").value} '
            f'{value("servo_engage_us").value}/{value("servo_release_us").value} us, '
            f'{"enabled" if self.logic.enabled else "disabled"}'
        )

    # ------------------------------------------------------------------ parameters
    def _declare_parameters(self) -> None:
        declare(
            self,
            'torque',
            0.16,
            'charging torque T [N*m] (side: torque_reference)',
            low=0.0,
            high=5.0,
        )
        declare(
            self,
            'impulse_limit',
            0.058,
            'impulse limit dzeta_lim [N*m*s]; brake when I_S*I_R/(I_S+I_R)*omega_rel >= it',
            low=1e-4,
            high=1.0,
        )
        declare(self, 'hold_time', 0.1, 'torque-off time after a brake [s]', low=0.0, high=5.0)
        declare(
            self,
            'release_delay',
            0.08,
            'time from the brake command to its release [s], <= hold_time and longer than the '
            'servo close time (sim: 57 ms travel + up to one 20 ms frame)',
            low=0.0,
            high=5.0,
        )
        declare(
            self,
            'inertia_body',
            robot.BODY_INERTIA,
            'I_S, body moment of inertia about the CoM [kg*m^2]',
            low=1e-6,
            high=10.0,
        )
        declare(
            self,
            'inertia_flywheel',
            robot.FLYWHEEL_INERTIA,
            'I_R, flywheel moment of inertia [kg*m^2]',
            low=1e-6,
            high=10.0,
        )
        declare(
            self,
            'torque_reference',
            'motor',
            'side of the gear torque is given on',
            choices=TORQUE_REFERENCES,
        )
        declare(
            self,
            'gear_ratio',
            robot.GEAR_RATIO,
            'motor turns per flywheel turn (torque_reference motor)',
            low=0.1,
            high=100.0,
            read_only=True,
        )
        declare(
            self,
            'trigger',
            'compensated',
            'compensated: the brake command goes out ahead so that the impulse at the lock is '
            "impulse_limit (servo model + ramp of omega_rel); plain: the paper's trigger, brake "
            'and torque cut on the first sample at the limit',
            read_only=True,
            choices=TRIGGERS,
        )
        declare(
            self,
            'servo_travel_time',
            0.057,
            'compensated: brake plate travel release -> engage [s] (sim servo: 57 ms)',
            low=0.0,
            high=1.0,
        )
        declare(
            self,
            'servo_frame_period',
            robot.SERVO_FRAME_PERIOD,
            'compensated: the servo takes a new pulse width at frame boundaries this far apart '
            '[s] (20 ms; 0: at once); the frame phase is learnt from each lock',
            low=0.0,
            high=0.1,
        )
        declare(
            self,
            'servo_latency',
            0.002,
            'compensated: brake command sample -> pulse width at the servo [s] (realtime graph '
            '~1-2 ms; a few ms off changes the lock impulse by < 0.5 %)',
            low=0.0,
            high=0.5,
        )
        declare(
            self,
            'encoder_delay',
            0.0025,
            'compensated: the encoder speed lags the true one by this [s] (half the EPOS2 5 ms '
            'velocity window)',
            low=0.0,
            high=0.5,
        )
        declare(
            self,
            'torque_delay',
            0.0025,
            'compensated: setpoint sample -> torque at the flywheel [s] (transport + the EPOS2 '
            '0.5 ms current loop)',
            low=0.0,
            high=0.5,
        )
        declare(
            self,
            'ramp_window',
            0.015,
            'compensated: time constant of the least-squares ramp of omega_rel [s]',
            low=0.001,
            high=1.0,
        )
        declare(
            self,
            'max_relative_speed',
            187.0,
            'highest flywheel speed relative to the body the motor reaches [rad/s] '
            '(EC 60 flat no-load 4300 rpm / 2.4); a higher trigger speed is rejected',
            low=1.0,
            high=10000.0,
        )
        declare(
            self,
            'servo_engage_us',
            robot.SERVO_ENGAGE_PULSE_US,
            'servo pulse width with the brake engaged [us]',
            low=PULSE_MIN_US,
            high=PULSE_MAX_US,
        )
        declare(
            self,
            'servo_release_us',
            robot.SERVO_RELEASE_PULSE_US,
            'servo pulse width with the brake released [us]',
            low=PULSE_MIN_US,
            high=PULSE_MAX_US,
        )
        declare(
            self,
            'servo_link',
            'topic',
            'brake servo link',
            read_only=True,
            choices=tuple(SERVO_LINKS),
        )
        declare(
            self,
            'encoder_timeout',
            0.05,
            'no encoder sample for this long [s, sim time]: torque 0, brake to stale_brake '
            '(the motor_driver watchdog timeout; a real EPOS2 on RS232 samples every ~10 ms); '
            f'at most {MAX_ENCODER_TIMEOUT:g} s: the torque charges the flywheel past the '
            'trigger speed in ~0.25 s, a longer timeout would leave a stance unwatched',
            low=0.002,
            high=MAX_ENCODER_TIMEOUT,
        )
        declare(
            self,
            'encoder_wall_timeout',
            0.5,
            'the same in wall time: the sim time of the last sample has not moved for this long '
            '(the clock or the samples stopped) [s, wall time]; 0: off (lockstep)',
            low=0.0,
            high=60.0,
        )
        declare(
            self,
            'stale_brake',
            'release',
            'brake state while the encoder is stale',
            choices=STALE_BRAKE_STATES,
        )
        declare(
            self,
            'setpoint_heartbeat',
            SETPOINT_HEARTBEAT,
            'send the torque setpoint when it changes and at least this often [s, sim time]; '
            'below encoder_timeout and motor_driver watchdog_timeout (the stack checks that '
            'one at start); 0: at every encoder sample (lockstep)',
            low=0.0,
            high=1.0,
        )
        declare(self, 'enabled', True, 'run the cycle from start-up (see also ~/enable)')

    def _validate_parameters(self, params) -> SetParametersResult:
        result = check_choices(
            params,
            {
                'torque_reference': TORQUE_REFERENCES,
                'trigger': TRIGGERS,
                'servo_link': tuple(SERVO_LINKS),
                'stale_brake': STALE_BRAKE_STATES,
            },
        )
        if not result.successful:
            return result
        get = lambda name: pending(self, params, name)  # noqa: E731
        heartbeat, timeout = get('setpoint_heartbeat'), get('encoder_timeout')
        if heartbeat is not None and timeout is not None and heartbeat >= timeout:
            # the same rule at start-up and at run time (1.0 s was accepted: 173 of 202 motor
            # states tripped): the setpoint stream is the driver's watchdog feed
            return SetParametersResult(
                successful=False,
                reason=f'setpoint_heartbeat {heartbeat:g} s must stay below encoder_timeout '
                f"{timeout:g} s (the control path's watchdog budget, as motor_driver "
                'watchdog_timeout)',
            )
        engage, release = get('servo_engage_us'), get('servo_release_us')
        if None not in (engage, release) and abs(engage - release) < MIN_PULSE_SEPARATION_US:
            return SetParametersResult(
                successful=False,
                reason=f'servo_engage_us {engage} and servo_release_us {release} are less than '
                f'{MIN_PULSE_SEPARATION_US} us apart: the plate would not move',
            )
        values = {name: get(name) for name in CYCLE_PARAMETERS}
        if None in values.values():
            return SetParametersResult(successful=True)  # checked once all are declared
        try:
            msi = self._msi_params(values)
        except ValueError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        max_speed = get('max_relative_speed')
        if max_speed is not None and float(msi.trigger_speed) > max_speed:
            return SetParametersResult(
                successful=False,
                reason=f'impulse_limit {values["impulse_limit"]:g} N*m*s needs a relative speed '
                f'of {float(msi.trigger_speed):.1f} rad/s > max_relative_speed {max_speed:g} '
                'rad/s: the brake would never fire',
            )
        return SetParametersResult(successful=True)

    def _encoder_check_timer(self, timeout: float):
        return self.create_timer(max(0.001, timeout / 4.0), self._check_encoder)

    def _msi_params(self, values: dict | None = None) -> MsiParams:
        if values is None:
            values = {name: self.get_parameter(name).value for name in CYCLE_PARAMETERS}
        return MsiParams(
            torque=flywheel_torque(
                values['torque'], values['torque_reference'], values['gear_ratio']
            ),
            impulse_limit=values['impulse_limit'],
            hold_time=values['hold_time'],
            release_delay=values['release_delay'],
            impulse_gain=impulse_gain(values['inertia_body'], values['inertia_flywheel']),
        )

    def _compensation(self) -> CompensationParams:
        value = self.get_parameter
        return CompensationParams(
            **{name: value(name).value for name in COMPENSATION_PARAMETERS},
            inertia_flywheel=value('inertia_flywheel').value,
        )

    def _apply_parameters(self, params) -> None:
        names = {param.name for param in params}
        for param in params:
            if param.name == 'enabled' and bool(param.value) != self.logic.enabled:
                self._set_enabled(bool(param.value), 'parameter enabled')
        if names & CYCLE_PARAMETERS:
            self.logic.cycle.params = self._msi_params()
        if hasattr(self.logic.cycle, 'compensation') and names & {
            *COMPENSATION_PARAMETERS,
            'inertia_flywheel',
        }:
            self.logic.cycle.compensation = self._compensation()
        if 'encoder_timeout' in names:  # the check runs at a quarter of the timeout
            self.destroy_timer(self._encoder_timer)
            self._encoder_timer = self._encoder_check_timer(
                self.get_parameter('encoder_timeout').value
            )
        if 'encoder_wall_timeout' in names:
            self._wall_watch.timeout = self.get_parameter('encoder_wall_timeout').value
        if 'setpoint_heartbeat' in names:
            self._setpoint_due.heartbeat = self.get_parameter('setpoint_heartbeat').value
        if names & {'servo_engage_us', 'servo_release_us'}:
            self.servo.set_pulse_widths(
                self.get_parameter('servo_engage_us').value,
                self.get_parameter('servo_release_us').value,
            )

    # ------------------------------------------------------------------ cycle
    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _set_brake(self, engage: bool, stamp) -> None:
        """Servo first (it is the latency-critical path), then the SI command."""
        self.servo.command(engage, stamp)
        msg = self._brake_msg
        msg.header.stamp = stamp
        msg.engage = engage
        self.brake_pub.publish(msg)
        self.logic.brake = engage

    def _set_torque(self, torque: float, stamp) -> None:
        """Publish the setpoint now (and count it as sent)."""
        self._setpoint_due.offer(torque, _stamp_seconds(stamp))
        self._publish_torque(torque, stamp)

    def _offer_torque(self, torque: float, stamp, t: float) -> None:
        """Publish the setpoint of sample ``t`` if it changed or the heartbeat is due."""
        if self._setpoint_due.offer(torque, t):
            self._publish_torque(torque, stamp)

    def _publish_torque(self, torque: float, stamp) -> None:
        msg = self._setpoint
        msg.header.stamp = stamp
        msg.torque = torque
        self.torque_pub.publish(msg)

    def _on_encoder(self, msg: EncoderState) -> None:
        if not self.gaps.armed:
            self.gaps.arm()  # the run's scheduling gaps, from its first sample
        stamp = msg.header.stamp
        t = _stamp_seconds(stamp)
        now = self._now()
        if t == 0.0:  # an unstamped source: fall back to the arrival time
            t = now
            stamp = self.get_clock().now().to_msg()
        step = self.logic.on_sample(now, t, msg.velocity)
        if step.restarted:
            self.get_logger().info('encoder samples are back: cycle restarts (charging)')
        if step.brake is not None:
            self._set_brake(step.brake, stamp)
        self._offer_torque(step.torque, stamp, t)
        out = step.out
        if out is not None:
            missed = int(out.missed[0])
            if missed > self._missed_seen:
                limit = float(self.logic.cycle.params.trigger_speed)
                self.get_logger().warning(
                    f'brake {int(out.hop[0])} did not lock: omega_rel {msg.velocity:.2f} rad/s '
                    f'at the end of the hold (trigger at {limit:.2f}); torque -T down to half '
                    f'of it, then charging ({missed} missed so far)'
                )
            self._missed_seen = missed
        if out is not None and out.triggered[0]:
            event = BrakeEvent()
            event.header.stamp = stamp
            event.hop = int(out.hop[0])
            event.relative_speed = msg.velocity
            event.impulse = float(out.impulse[0])
            event.torque = float(self.logic.cycle.torque[0])
            event.stance_time = float(out.stance_time[0])
            self.event_pub.publish(event)
            self.brakes += 1
            self.get_logger().info(
                f'brake {event.hop}: omega_rel {event.relative_speed:.2f} rad/s, dzeta '
                f'{event.impulse:.4f} N*m*s, stance {event.stance_time:.3f} s',
                throttle_duration_sec=1.0,
            )

    def _check_encoder(self) -> None:
        stale_brake = self.get_parameter('stale_brake').value
        step = self.logic.check(
            self._now(), self.get_parameter('encoder_timeout').value, stale_brake == 'engage'
        )
        if step is None:
            return
        self._go_stale(step, f'no sample for {step.elapsed:.3f} s', stale_brake)

    def _on_sim_paused(self, msg: Bool) -> None:
        self._sim_paused = bool(msg.data)

    def _check_encoder_wall(self) -> None:
        watch = self._wall_watch
        if self._sim_paused and self._paused_sub.get_publisher_count():
            watch.hold(time.monotonic())  # sim time stands still on purpose
            return
        if not watch.check(self.logic.last_sample, time.monotonic()):
            return
        stale_brake = self.get_parameter('stale_brake').value
        now = self._now()
        step = self.logic.go_stale(now, stale_brake == 'engage')
        self._go_stale(
            step,
            f'no new sample in {watch.timeout:g} s of wall time (sim time {now:.3f} s: the '
            'clock or the encoder stopped)',
            stale_brake,
        )

    def _report_values(self) -> dict:
        return {
            'trips stale_encoder': self.stale_trips,
            'brakes': self.brakes,
            'missed locks': self._missed_seen,
            'enabled': 'yes' if self.logic.enabled else 'no',
        }

    def _report_status(self):
        if self.logic.stale:
            return WARN, 'encoder stale: torque 0 until samples are back'
        return OK, 'running' if self.logic.enabled else 'disabled'

    def _go_stale(self, step, why: str, stale_brake: str) -> None:
        stamp = self.get_clock().now().to_msg()
        if step.newly_stale:
            self.stale_trips += 1
            self.get_logger().error(f'encoder stale: {why}; torque 0, brake {stale_brake}')
        if step.brake is not None:
            self._set_brake(step.brake, stamp)
        self._set_torque(0.0, stamp)

    def _on_enable(self, request: SetBool.Request, response: SetBool.Response):
        response.message = self._set_enabled(bool(request.data), '~/enable')
        response.success = True
        # the parameter follows, so `ros2 param get ... enabled` tells the truth
        self.set_parameters([Parameter('enabled', value=self.logic.enabled)])
        return response

    def _set_enabled(self, enabled: bool, source: str) -> str:
        """Start (a fresh stance) or stop (torque 0, brake released) the cycle; logs and
        returns what happened, with the sim time and who asked."""
        now = self._now()
        changed, brake = self.logic.set_enabled(enabled)
        if not changed:
            message = f'cycle already {"enabled" if enabled else "disabled"} ({source})'
        elif enabled:
            message = f'cycle enabled by {source} at t={now:.3f} s: a fresh stance'
        else:
            stamp = self.get_clock().now().to_msg()
            if brake is not None:
                self._set_brake(brake, stamp)
            self._set_torque(0.0, stamp)
            message = f'cycle disabled by {source} at t={now:.3f} s: torque 0, brake released'
        self.get_logger().info(message)
        return message

    def stop(self) -> None:
        """Torque 0 and brake released before the node goes (each step on its own)."""
        self.gaps.disarm()  # going: waits for acknowledgements are not scheduling gaps
        stamp = stamp_after(self.get_clock().now().to_msg(), self._setpoint.header.stamp)
        safe_steps(
            self,
            lambda: self._set_torque(0.0, stamp),
            lambda: self.logic.brake and self._set_brake(False, stamp),
            lambda: self.torque_pub.wait_for_all_acked(Duration(seconds=0.3)),
            self.servo.close,
        )


def main(args=None) -> None:
    run_driver(BrakeTrigger, NODE_NAME, args)


if __name__ == '__main__':
    main()
