"""`ros2 run robbit_sim sim_node`: the simulated robot, standing in for the hardware.

Per control period (1 ms, = the EPOS2 sample period) the node runs `control_period /
physics.dt` physics steps (5 by default). In each step the EPOS2 model turns the last
hw/motor/command current into flywheel torque (current loop lag, speed limit) and the servo
model turns the last hw/servo/command pulse width into a plate angle, whose position drives
the physics brake level. At the end of the period it publishes, stamped with the sim time of
the period boundary t_k:

- /clock (rosgraph_msgs/Clock): the only clock of the graph, monotonic; every other node runs
  with use_sim_time. ~/reset does not rewind it.
- hw/motor/feedback (HwMotorFeedback, sensor-data QoS): the EPOS2 sample latched at t_k.
- sim/state (RobotState, reliable depth 10): ground truth at t_k; normal/tangential impulses
  are summed over the publish interval, brake_locked is true if the flywheel was locked in
  any step of it, in_contact is the last step's.

Commands are taken in device units only (hw/motor/command: HwMotorCommand.current_ma,
hw/servo/command: HwServoCommand.pulse_us; both reliable). A current beyond the EPOS2 limit is
clamped, a pulse outside [servo.pulse_min_us, servo.pulse_max_us] is ignored; both with a
throttled warning.

Pacing (parameter `pacing`, read-only: the stack sets the graph up for it at start-up, the
drivers' heartbeats and watchdogs, the control path's priority):
- realtime: sim time runs at `realtime_factor` times the wall clock; a stall of the node is
  caught up at most `realtime_catchup` times faster than the clock, or, beyond
  `realtime_max_lag`, given up and counted as a slip (robbit_sim.realtime), never stepped
  through in a burst the controllers cannot follow;
- max: no sleeping;
- lockstep: after publishing period k's feedback (stamp t_k), the node waits until a
  hw/motor/command whose header.stamp is exactly t_k arrives, then steps to t_{k+1}; commands
  stamped for another period are ignored. Until the first such command has arrived it
  publishes the same feedback again every `lockstep_resend_period` (best-effort loss while
  the endpoints are still matching); later a repeat would make the controller process a
  sample twice, so it only waits. After `lockstep_timeout` s of wall time it proceeds with a
  warning. Servo commands take effect at the first period boundary after their header.stamp,
  so their arrival order against the motor command does not matter: two lockstep runs are
  identical.

`SimulatedHardware` (hardware.py: physics + device models, one period per compiled call) uses
no ROS API; only `SimNode` translates messages and parameters to calls on it.
"""

from __future__ import annotations

import time

from rcl_interfaces.msg import SetParametersResult
import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Bool
from std_srvs.srv import Trigger

from robbit_common import params as robbit_params
from robbit_common.diagnostics import OK, WARN
from robbit_common.params import STARTUP_ERRORS, RobbitNode, declare_all, startup_failed
from robbit_common.polled import MessageWait, PolledGroup
from robbit_common.published import CountedPublishers
from robbit_common.qos import contract_qos
from robbit_common.sched_gap import GapWatch
from robbit_common.stop_flag import StopFlag, stop_on_signals
from robbit_msgs.msg import HwMotorCommand, HwMotorFeedback, HwServoCommand, RobotState
from robbit_msgs.srv import SetRobotState, StepSimulation

from .hardware import NS_PER_S, PeriodState, SimulatedHardware, build_hardware  # noqa: F401
from .realtime import RealtimePacer
from .sim_params import (
    SIM_SPECS,
    check_sim_values,
    defaults,
)

_SENT_MASK = 4095  # feedback send times kept for the latency of the commands answering them
_SERVICE_POLL = 0.05  # [s] wall time between executor passes (services, parameters)
_MIN_SLEEP = 50e-6  # [s] realtime: the least the loop blocks per period, even when behind
_PAUSED_POLL = 0.02  # [s] wall time between executor passes while paused


# --------------------------------------------------------------------------------------------
# ROS node


class SimNode(CountedPublishers, RobbitNode):
    """The hardware stand-in; `run()` is its loop (pacing needs more than a timer)."""

    def __init__(self) -> None:
        super().__init__('sim_node')
        self._values = defaults(SIM_SPECS)
        self._spec_names = set(self._values)
        # validator first, so a bad YAML fails at start-up with the reason
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        self._values.update(declare_all(self, SIM_SPECS))
        problem = check_sim_values(self._values)
        if problem:
            raise ValueError(problem)
        self.hw = build_hardware(self._values)
        params = self.hw.params
        if (
            params.brake_model == 'servo'
            and abs(params.servo_travel_time - self.hw.servo.travel_time) > params.dt
        ):
            self.get_logger().warning(
                f'physics.servo_travel_time {params.servo_travel_time:.4f} s differs from the '
                f'servo model travel time {self.hw.servo.travel_time:.4f} s'
            )

        period = self.hw.control_period
        self._clock_every = round(1.0 / (period * self._values['clock_publish_rate']))
        self._state_every = round(1.0 / (period * self._values['state_publish_rate']))

        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        # A reliable writer keeps the last `depth` samples until every reader acked them: 1 s
        # of the 1 kHz truth, so readers that take in batches (recorder, mocap) lose nothing.
        reliable_history = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        self.clock_pub = self.create_publisher(Clock, '/clock', reliable_history)
        self.feedback_pub = self.create_publisher(
            HwMotorFeedback, 'hw/motor/feedback', qos_profile_sensor_data
        )
        self.state_pub = self.create_publisher(RobotState, 'sim/state', reliable_history)
        # Commands are taken by the loop itself (_take_commands), never by the executor.
        commands = PolledGroup()
        self.motor_sub = self.create_subscription(
            HwMotorCommand,
            'hw/motor/command',
            self._on_motor_command,
            reliable,
            callback_group=commands,
        )
        self.servo_sub = self.create_subscription(
            HwServoCommand,
            'hw/servo/command',
            self._on_servo_command,
            reliable,
            callback_group=commands,
        )
        self._command_wait = MessageWait(self, (self.motor_sub, self.servo_sub))
        self.create_service(Trigger, '~/reset', self._on_reset)
        self.create_service(Trigger, '~/start', self._on_start)
        self._init_simulation_control()

        self._running = self._values['autostart']
        self._command_stamp_ns = -1  # stamp of the newest hw/motor/command
        self._lockstep_commands: dict[int, int] = {}  # sample stamp -> current [mA], held
        self._lockstep_applied_ns = -1  # stamp of the last command lockstep applied
        self._lockstep_first_ns = None  # the sample of the first handshake
        self._servo_queue: list[tuple[int, int]] = []  # (stamp ns, pulse), in arrival order
        self._reset_requested = False
        self.lockstep_timeouts = 0
        self.off_period_commands = 0
        self._controller_seen = False
        self._clock_ready = False
        self.bad_commands = 0
        self._clock_msg = Clock()
        self._wall_start = None
        self._sim_start_ns = 0
        self._log_wall = None
        self._log_sim_ns = 0
        self.pacer = RealtimePacer(
            self.hw.period_ns,
            self._values['realtime_factor'],
            self._values['realtime_catchup'],
            self._values['realtime_max_lag'],
        )
        self._next_service_poll = 0.0
        self._feedback_msg = HwMotorFeedback()
        # wall time (system clock, as rmw's receive stamps) each feedback sample went out
        self._sent_index = [-1] * (_SENT_MASK + 1)
        self._sent_wall = [0] * (_SENT_MASK + 1)
        self.servo_latencies: list[float] = []  # [ms]
        self._state_msg = RobotState()
        self.stepping = False  # the loop is stepping (False again once it has stopped)
        # Its counters on /diagnostics, for the stack's health line (robbit_common.diagnostics)
        self.gaps = GapWatch().start()
        report = self.start_diagnostics()
        report.add_values(self._report_values)
        report.add_values(self.gaps.values)
        report.set_status(self._report_status)
        self.get_logger().info(
            f'sim_node: pacing {self._values["pacing"]}'
            f' (factor {self._values["realtime_factor"]:g}), control period '
            f'{period * 1e3:g} ms = {self.hw.steps_per_period} physics steps, brake model '
            f'{params.brake_model}, /clock {self._values["clock_publish_rate"]:g} Hz, '
            f'sim/state {self._values["state_publish_rate"]:g} Hz'
            + ('' if self._running else '; holding at t = 0 until ~/start')
        )

    # -- parameters -------------------------------------------------------------------------

    def _validate_parameters(self, parameters):
        changes = {p.name: p.value for p in parameters if p.name in self._spec_names}
        if not changes:
            return SetParametersResult(successful=True)  # use_sim_time etc.: not ours
        candidate = dict(self._values)
        # during declaration the other parameters may still be undeclared: use their overrides
        for name, override in getattr(self, '_parameter_overrides', {}).items():
            if name in self._spec_names and not self.has_parameter(name):
                candidate[name] = override.value
        candidate.update(changes)
        problem = check_sim_values(candidate)
        return SetParametersResult(successful=not problem, reason=problem)

    def _apply_parameters(self, parameters):
        for p in parameters:
            if p.name in self._spec_names:
                self._values[p.name] = p.value
        if hasattr(self, 'pacer'):  # not while the parameters are being declared
            self.pacer.configure(
                self._values['realtime_factor'],
                self._values['realtime_catchup'],
                self._values['realtime_max_lag'],
            )

    # -- callbacks --------------------------------------------------------------------------

    # one call site per stream: rclpy throttles per call site
    def _warn_motor(self, text: str) -> None:
        self.bad_commands += 1
        self.get_logger().warning(f'hw/motor/command: {text}', throttle_duration_sec=1.0)

    def _warn_servo(self, text: str) -> None:
        self.bad_commands += 1
        self.get_logger().warning(f'hw/servo/command: {text}', throttle_duration_sec=1.0)

    def _on_motor_command(self, msg) -> None:
        stamp = msg.header.stamp.sec * NS_PER_S + msg.header.stamp.nanosec
        now = self.hw.time_ns
        if self._values['pacing'] == 'lockstep':
            if stamp > now or stamp <= self._lockstep_applied_ns or stamp % self.hw.period_ns:
                # an answer to no outstanding sample (late after a timeout, or from an earlier
                # run): applying it would make the run depend on message timing
                self.off_period_commands += 1
                self.get_logger().warning(
                    f'lockstep: hw/motor/command stamped {stamp / NS_PER_S:.3f} s while at '
                    f'{now / NS_PER_S:.3f} s: ignored ({self.off_period_commands} so far)',
                    throttle_duration_sec=5.0,
                )
                return
            # held until its boundary (lockstep_command_delay periods after its sample)
            self._lockstep_commands[stamp] = msg.current_ma
            self._command_stamp_ns = max(self._command_stamp_ns, stamp)
            return
        problem = self.hw.command_current(msg.current_ma)
        if problem:
            self._warn_motor(problem)
        self._command_stamp_ns = stamp

    def _on_servo_command(self, msg) -> None:
        stamp = msg.header.stamp.sec * NS_PER_S + msg.header.stamp.nanosec
        if stamp > self.hw.time_ns + NS_PER_S:
            # stamped by a wall clock (no use_sim_time) or from the future: use it now
            self.get_logger().warning(
                f'hw/servo/command stamped {stamp / NS_PER_S:.3f} s, more than 1 s after the '
                f'sim time {self.hw.time_ns / NS_PER_S:.3f} s: applied now',
                throttle_duration_sec=5.0,
            )
            stamp = 0
        self._servo_queue.append((stamp, int(msg.pulse_us)))

    def _on_reset(self, request, response):
        # done between periods by the loop, so a reset never lands inside a period
        self._reset_requested = True
        response.success = True
        response.message = (
            f'robot back at rest at sim time {self.hw.time_ns / NS_PER_S:.3f} s '
            '(the clock is not rewound)'
        )
        return response

    def _on_start(self, request, response):
        response.success = True
        response.message = 'already running' if self._running else 'started'
        self._running = True
        return response

    # -- simulation control (simulation_interfaces' operations, docs/sim.md) ----------------

    def _init_simulation_control(self) -> None:
        """~/pause, ~/resume, ~/is_paused, ~/step_simulation, ~/set_robot_state, sim/paused.

        Requests take effect at a period boundary, between two periods (as ~/reset): the loop
        applies them and answers (the service callbacks are coroutines waiting for that)."""
        # latched: a controller that joins late still learns that the clock stands still
        self.paused_pub = self.create_publisher(Bool, 'sim/paused', contract_qos('sim/paused', 1))
        self.create_service(Trigger, '~/pause', self._on_pause)
        self.create_service(Trigger, '~/resume', self._on_resume)
        self.create_service(Trigger, '~/is_paused', self._on_is_paused)
        self.create_service(StepSimulation, '~/step_simulation', self._on_step)
        self.create_service(SetRobotState, '~/set_robot_state', self._on_set_robot_state)
        self._paused = False
        self._pause_requested: bool | None = None  # True: pause, False: resume (next boundary)
        self._steps_left = 0  # periods a ~/step_simulation still runs
        self._step_from_ns = 0
        self._waiters: list[tuple[str, Future]] = []  # answered by the loop
        self._state_request = None  # (q, u) for ~/set_robot_state
        self._paused_since = None  # wall time the current pause began
        self.paused_wall = 0.0  # [s] wall time spent paused (the real-time factor leaves it out)
        self.pauses = 0
        self.stepped_periods = 0
        self.paused_pub.publish(Bool(data=False))

    def _answer(self, kind: str, text: str) -> None:
        for waiting, future in [w for w in self._waiters if w[0] == kind]:
            future.set_result(text)
            self._waiters.remove((waiting, future))

    def _wait_for_loop(self, kind: str) -> Future:
        future = Future()
        self._waiters.append((kind, future))
        return future

    async def _on_pause(self, request, response):
        if self._paused:
            response.success = True
            response.message = f'already paused at sim time {self.hw.time_ns / NS_PER_S:.6f} s'
            return response
        self._pause_requested = True
        response.message = await self._wait_for_loop('pause')
        response.success = True
        return response

    async def _on_resume(self, request, response):
        if not self._paused:
            self._pause_requested = None
            response.success = True
            response.message = 'not paused'
            return response
        self._pause_requested = False
        response.message = await self._wait_for_loop('resume')
        response.success = True
        return response

    def _on_is_paused(self, request, response):
        response.success = self._paused  # simulation_interfaces' STATE_PAUSED
        response.message = (
            f'{"paused" if self._paused else "playing"} at sim time '
            f'{self.hw.time_ns / NS_PER_S:.6f} s, pacing {self._values["pacing"]}'
        )
        return response

    async def _on_step(self, request, response):
        if not self._paused or self._steps_left:
            response.success = False
            response.status_message = (
                'stepping runs from a paused simulation: call ~/pause first'
                if not self._paused
                else f'still stepping ({self._steps_left} periods left)'
            )
            return response
        if request.steps == 0:
            response.success = False
            response.status_message = 'steps must be at least 1'
            return response
        self._step_from_ns = self.hw.time_ns
        self._steps_left = int(request.steps)
        self._end_pause_interval()  # the stepped periods run: their wall time is not paused
        self.pacer.reset()  # realtime pacing starts from the first stepped period
        response.status_message = await self._wait_for_loop('step')
        response.success = True
        return response

    async def _on_set_robot_state(self, request, response):
        q = (request.x, request.y, request.phi, request.flywheel_angle)
        u = (request.x_dot, request.y_dot, request.phi_dot, request.flywheel_velocity)
        self._state_request = (q, u)
        problem = await self._wait_for_loop('state')
        response.success = not problem.startswith('refused')
        response.status_message = problem
        return response

    def _publish_clock_now(self) -> None:
        """/clock at the current boundary (a pause or a step ends between two /clock ticks)."""
        self._clock_msg.clock.sec, self._clock_msg.clock.nanosec = divmod(
            self.hw.time_ns, NS_PER_S
        )
        self.clock_pub.publish(self._clock_msg)

    def _simulation_control(self, executor) -> bool:
        """At a period boundary: apply set-state, pause and resume requests; True while paused
        (then nothing is published or stepped: sim time stands still)."""
        t = self.hw.time_ns / NS_PER_S
        if self._state_request is not None:
            q, u = self._state_request
            self._state_request = None
            problem = self.hw.set_robot_state(q, u)
            if problem:
                self._answer('state', f'refused: {problem}')
            else:
                self._servo_queue.clear()
                self.get_logger().info(f'~/set_robot_state: q {q}, u {u} at sim time {t:.3f} s')
                self._answer('state', f'robot state set at sim time {t:.6f} s')
        if self._pause_requested is True and not self._paused:
            self._paused, self._paused_since = True, time.monotonic()
            self.pacer.reset()
            self.pauses += 1
            self._publish_clock_now()
            self.paused_pub.publish(Bool(data=True))
            self.get_logger().info(f'~/pause: paused at sim time {t:.6f} s')
            self._answer('pause', f'paused at sim time {t:.6f} s')
        elif self._pause_requested is False and self._paused:
            self._paused = False
            now = time.monotonic()
            paused_for = self.paused_wall
            self._end_pause_interval()
            self._paused_since = None
            paused_for = self.paused_wall - paused_for
            self.pacer.reset()  # realtime pacing starts from here
            self._log_wall, self._log_sim_ns = now, self.hw.time_ns
            self.paused_pub.publish(Bool(data=False))
            self.get_logger().info(
                f'~/resume: playing from sim time {t:.6f} s (paused {paused_for:.3f} s of '
                'wall time since the pause or the last step)'
            )
            self._answer('resume', f'playing from sim time {t:.6f} s')
        self._pause_requested = None
        if self._paused and not self._steps_left:
            self._take_commands()
            executor.spin_once(timeout_sec=_PAUSED_POLL)
            return True
        return False

    def _end_pause_interval(self) -> None:
        """Count the wall time paused so far (the real-time factor leaves it out)."""
        now = time.monotonic()
        if self._paused_since is not None:
            self.paused_wall += now - self._paused_since
        self._paused_since = now

    def _stepped(self) -> None:
        """After a period of a ~/step_simulation: the last one publishes /clock and answers."""
        self._steps_left -= 1
        self.stepped_periods += 1
        if self._steps_left == 0:
            self._publish_clock_now()
            self.pacer.reset()
            self._paused_since = time.monotonic()  # paused again from here
            n = round((self.hw.time_ns - self._step_from_ns) / self.hw.period_ns)
            text = (
                f'stepped {n} periods: sim time {self._step_from_ns / NS_PER_S:.6f} -> '
                f'{self.hw.time_ns / NS_PER_S:.6f} s; paused'
            )
            self.get_logger().info(f'~/step_simulation: {text}')
            self._answer('step', text)

    # -- the loop ---------------------------------------------------------------------------

    def _lockstep_servo_due(self) -> int:
        """Lockstep: servo commands apply with the motor command of the same sample (stamps up
        to the one just waited for); with no delay, one period after their sample (as ever)."""
        if self._values['lockstep_command_delay'] == 0:
            return self.hw.time_ns - 1
        return self._lockstep_applied_ns

    def _apply_due_servo_commands(self, latest_ns: int | None = None) -> None:
        if not self._servo_queue:
            return
        # due: stamped before this boundary, or up to `latest_ns` (lockstep)
        limit = self.hw.time_ns - 1 if latest_ns is None else latest_ns
        due = [c for c in self._servo_queue if c[0] <= limit or c[0] == 0]
        if not due:
            return
        self._servo_queue = [c for c in self._servo_queue if not (c[0] <= limit or c[0] == 0)]
        for _, pulse in sorted(due, key=lambda c: c[0]):  # stable: arrival order for ties
            problem = self.hw.command_pulse(pulse)
            if problem:
                self._warn_servo(problem)

    def publish_period(self) -> None:
        """Publish /clock, feedback and state for the current period boundary."""
        hw = self.hw
        t_ns = hw.time_ns
        sec, nanosec = divmod(t_ns, NS_PER_S)
        k = hw.period_index
        if k % self._clock_every == 0:
            self._clock_msg.clock.sec, self._clock_msg.clock.nanosec = sec, nanosec
            self.clock_pub.publish(self._clock_msg)
        counts, rpm, current, statusword = hw.feedback()
        fb = self._feedback_msg
        fb.header.stamp.sec, fb.header.stamp.nanosec = sec, nanosec
        fb.position_counts = int(counts)
        fb.velocity_rpm = int(rpm)
        fb.current_ma = int(current)
        fb.statusword = int(statusword)
        self.feedback_pub.publish(fb)
        slot = k & _SENT_MASK
        self._sent_index[slot], self._sent_wall[slot] = k, time.time_ns()
        if k % self._state_every == 0:
            s = hw.state()
            msg = self._state_msg
            msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
            msg.x, msg.y, msg.phi = s.x, s.y, s.phi
            msg.x_dot, msg.y_dot, msg.phi_dot = s.x_dot, s.y_dot, s.phi_dot
            msg.flywheel_angle, msg.flywheel_velocity = s.flywheel_angle, s.flywheel_velocity
            msg.in_contact = s.in_contact
            msg.normal_impulse, msg.tangential_impulse = s.normal_impulse, s.tangential_impulse
            msg.brake_locked = s.brake_locked
            msg.energy = s.energy
            self.state_pub.publish(msg)

    def _clock_subscribers_ready(self) -> bool:
        """Start-up (any pacing): hold t = 0 until /clock has wait_for_clock_subscribers."""
        if self._clock_ready:
            return True
        needed = self._values['wait_for_clock_subscribers']
        have = self.clock_pub.get_subscription_count()
        if have >= needed:
            self._clock_ready = True
            return True
        self.get_logger().info(
            f'holding t = 0: /clock has {have} of {needed} subscribers',
            throttle_duration_sec=5.0,
        )
        return False

    def _wait_for_controller(self, executor) -> bool:
        """Lockstep start-up: hold t = 0 until a controller is connected (True when it is)."""
        if self.feedback_pub.get_subscription_count() and self.motor_sub.get_publisher_count():
            self._controller_seen = True
            return True
        self.get_logger().info(
            'lockstep: holding t = 0 until hw/motor/feedback has a subscriber and '
            'hw/motor/command a publisher',
            throttle_duration_sec=5.0,
        )
        executor.spin_once(timeout_sec=0.05)
        return False

    def _wait_lockstep(self, executor) -> None:
        """Wait for the command this boundary applies, then apply it (before the step).

        The first handshake waits for the answer to the sample just published (with resends);
        after it, boundary n applies the answer to sample n - lockstep_command_delay, so that
        many samples are in flight while the controller works.
        """
        period = self.hw.period_ns
        if self._lockstep_first_ns is None:
            t_ns = self.hw.time_ns
        else:
            t_ns = self.hw.time_ns - self._values['lockstep_command_delay'] * period
            if t_ns < self._lockstep_first_ns:
                return  # nothing answered that far back yet: the current stays as it is
        self._wait_for_command(executor, t_ns)
        if self._lockstep_first_ns is None:
            self._lockstep_first_ns = t_ns
            if self._values['lockstep_command_delay'] > 0:
                return  # it applies lockstep_command_delay periods from now
        current = self._lockstep_commands.pop(t_ns, None)
        for stamp in [s for s in self._lockstep_commands if s < t_ns]:
            del self._lockstep_commands[stamp]
        self._lockstep_applied_ns = t_ns
        if current is not None:
            problem = self.hw.command_current(current)
            if problem:
                self._warn_motor(problem)

    def _wait_for_command(self, executor, t_ns: int) -> None:
        timeout = self._values['lockstep_timeout']
        resend = self._values['lockstep_resend_period']
        start = time.monotonic()
        next_resend = start + resend
        while t_ns not in self._lockstep_commands:
            now = time.monotonic()
            if now - start >= timeout:
                self.lockstep_timeouts += 1
                self.get_logger().warning(
                    f'lockstep: no hw/motor/command stamped {t_ns / NS_PER_S:.3f} s within '
                    f'{timeout:g} s (publishers: {self.motor_sub.get_publisher_count()}); '
                    f'proceeding with the last command ({self.lockstep_timeouts} timeouts)',
                    throttle_duration_sec=5.0,
                )
                return
            if now >= next_resend and self._command_stamp_ns < 0:
                self.feedback_pub.publish(self._feedback_msg)
                next_resend = now + resend
            wake = start + timeout
            if self._command_stamp_ns < 0:
                wake = min(next_resend, wake)
            # wait on the two command subscriptions only; services between waits
            self._command_wait.wait(max(0.0, min(wake - now, 0.05)))
            self._poll(executor)
            if self._reset_requested or self._values['pacing'] != 'lockstep' or _STOP.is_set():
                return

    def _wait_realtime(self, executor) -> None:
        # when the next boundary is due: on the clock, or catching up at a bounded rate after
        # a stall of this process (robbit_sim.realtime; a burst would trip the controllers)
        slips = self.pacer.slips
        target = self.pacer.next_wake(self.hw.time_ns, time.monotonic())
        if self.pacer.slips != slips:
            self._warn_slip()
        self._poll(executor)
        remaining = target - time.monotonic()
        if remaining > 0.0:
            # Commands apply at the period boundary whenever they arrive in it: sleep, then
            # take them. (A wait in the executor here, once per period, cost more CPU than
            # the whole physics of the period.) Sleeping also lets the drivers, at the same
            # real-time priority on the same CPU (graph.CONTROL_CPU), run.
            time.sleep(remaining)
            self._take_commands()
        else:
            # no time to sleep (the host cannot keep the factor): block for a moment all the
            # same, or at SCHED_FIFO the node would hold its CPU (and the drivers and kernel
            # threads pinned there) for as long as it is behind
            time.sleep(_MIN_SLEEP)

    def _warn_slip(self) -> None:
        pacer = self.pacer
        self.get_logger().warning(
            f'realtime: more than {pacer.max_lag:g} s behind the clock at sim time '
            f'{self.hw.time_ns / NS_PER_S:.3f} s (the host did not run the sim): '
            f'{pacer.slipped * 1e3:.0f} ms given up in {pacer.slips} slip(s) so far',
            throttle_duration_sec=5.0,
        )

    def _take_commands(self) -> None:
        for sub in (self.motor_sub, self.servo_sub):
            while True:
                with sub.handle:
                    taken = sub.handle.take_message(sub.msg_type, sub.raw)
                if taken is None:
                    break
                if sub is self.servo_sub:
                    self._time_servo_command(taken[0], taken[1])
                sub.callback(taken[0])

    def _time_servo_command(self, msg, info) -> None:
        """Wall time from the feedback sample a servo command answers to its arrival here."""
        stamp = msg.header.stamp.sec * NS_PER_S + msg.header.stamp.nanosec
        k, rest = divmod(stamp, self.hw.period_ns)
        received = info.get('received_timestamp') or 0
        slot = k & _SENT_MASK
        if rest == 0 and received and self._sent_index[slot] == k:
            self.servo_latencies.append((received - self._sent_wall[slot]) * 1e-6)

    def _latency_percentiles(self):
        """(p50, p99, max, count) of the servo command latency [ms], None before any."""
        values = sorted(self.servo_latencies)
        if not values:
            return None

        def pct(q):
            return values[min(len(values) - 1, round(q * (len(values) - 1)))]

        return pct(0.5), pct(0.99), values[-1], len(values)

    def _report_values(self) -> dict:
        """What the sim counts, for its /diagnostics report."""
        pacer = self.pacer
        values = {
            'sim time [s]': self.hw.time_ns / NS_PER_S,
            'pacing': self._values['pacing'],
            'stepping': 'yes' if self.stepping else 'no',
            'slips': pacer.slips,
            'slipped [ms]': round(pacer.slipped * 1e3, 3),
            'largest lag [ms]': round(max(pacer.largest_lag, 0.0) * 1e3, 3),
            'lockstep timeouts': self.lockstep_timeouts,
            'off-period commands': self.off_period_commands,
            'bad commands': self.bad_commands,
            'real-time factor': round(self.real_time_factor(), 4),
            'paused': 'yes' if self._paused else 'no',
            'pauses': self.pauses,
            'paused [s]': round(self.paused_wall, 3),
            'stepped periods': self.stepped_periods,
        }
        latency = self._latency_percentiles()
        if latency is not None:
            values['servo latency p50 [ms]'] = round(latency[0], 3)
            values['servo latency p99 [ms]'] = round(latency[1], 3)
            values['servo latency max [ms]'] = round(latency[2], 3)
        return values

    def _report_status(self):
        if self.pacer.slips:
            return WARN, (
                f'{self.pacer.slips} realtime slips ({self.pacer.slipped * 1e3:.0f} ms of sim '
                'time not caught up): the host did not run the sim for that long'
            )
        if self._paused:
            return OK, f'paused at sim time {self.hw.time_ns / NS_PER_S:.3f} s'
        return OK, 'stepping' if self.stepping else 'holding'

    def real_time_factor(self) -> float:
        """Sim seconds per wall second since the clock started, the time paused left out (0
        before the start)."""
        if self._wall_start is None:
            return 0.0
        now = time.monotonic()
        stepping = self._steps_left > 0
        ongoing = self._paused and not stepping and self._paused_since is not None
        paused = self.paused_wall + (now - self._paused_since if ongoing else 0.0)
        running = now - self._wall_start - paused
        return (self.hw.time_ns - self._sim_start_ns) / NS_PER_S / max(running, 1e-9)

    def latency_summary(self) -> str:
        """'servo command latency ...: p50 x ms, p99 y ms ...' or '' before any brake."""
        latency = self._latency_percentiles()
        if latency is None:
            return ''
        p50, p99, largest, count = latency

        return (
            'servo command latency (feedback sample out -> hw/servo/command in, wall): '
            f'p50 {p50:.2f} ms, p99 {p99:.2f} ms, max {largest:.2f} ms over {count} commands'
        )

    def _poll(self, executor) -> None:
        """Take waiting commands without a wait set; the executor only every few ms.

        A full executor pass (wait set of every entity, parameter services included) costs
        about 0.25 ms here, as much as the physics of a period; commands are taken directly
        each period and services/parameters are served every `_SERVICE_POLL` s of wall time.
        """
        self._take_commands()
        now = time.monotonic()
        if now >= self._next_service_poll:
            self._next_service_poll = now + _SERVICE_POLL
            executor.spin_once(timeout_sec=0.0)

    def _log_rtf(self, final: bool = False) -> None:
        now = time.monotonic()
        if self._wall_start is None:
            return
        period = self._values['rtf_log_period']
        if not final and (period <= 0.0 or now - self._log_wall < period):
            return
        sim_ns = self.hw.time_ns
        recent = (sim_ns - self._log_sim_ns) / NS_PER_S / max(now - self._log_wall, 1e-9)
        running = now - self._wall_start - self.paused_wall  # the time paused does not count
        total = (sim_ns - self._sim_start_ns) / NS_PER_S / max(running, 1e-9)
        self.get_logger().info(
            f'{"final: " if final else ""}sim time {sim_ns / NS_PER_S:.3f} s, real-time factor '
            f'{recent:.2f} (last {now - self._log_wall:.1f} s), {total:.2f} overall, pacing '
            f'{self._values["pacing"]}, lockstep timeouts {self.lockstep_timeouts}, '
            f'off-period commands {self.off_period_commands}, bad commands {self.bad_commands}'
            + (
                f', realtime slips {self.pacer.slips} ({self.pacer.slipped * 1e3:.0f} ms)'
                if self._values['pacing'] == 'realtime'
                else ''
            )
            + (
                f', paused {self.pauses} time(s) for {self.paused_wall:.1f} s, '
                f'{self.stepped_periods} periods stepped'
                if self.pauses
                else ''
            )
        )
        self._log_wall, self._log_sim_ns = now, sim_ns

    def run(self, executor, until_sim_time: float | None = None) -> None:
        """The loop: publish period k, wait per pacing, step to k + 1; until shutdown."""
        while self.context.ok() and not _STOP.is_set():
            if not self._running or not self._clock_subscribers_ready():
                executor.spin_once(timeout_sec=0.05)
                continue
            if self._wall_start is None:
                self._wall_start = self._log_wall = time.monotonic()
                self._sim_start_ns = self._log_sim_ns = self.hw.time_ns
                self.stepping = True
                self.gaps.arm()
            if self._reset_requested:
                self._reset_requested = False
                self._servo_queue.clear()
                self.hw.reset()
                self.get_logger().info(
                    f'~/reset: robot at rest at sim time {self.hw.time_ns / NS_PER_S:.3f} s'
                )
            if self._simulation_control(executor):
                continue  # paused
            pacing = self._values['pacing']
            if (
                pacing == 'lockstep'
                and not self._controller_seen
                and not self._wait_for_controller(executor)
            ):
                continue
            if pacing != 'lockstep':
                self._apply_due_servo_commands()
            self.publish_period()
            if pacing == 'lockstep':
                self._poll(executor)
                self._wait_lockstep(executor)
                self._apply_due_servo_commands(self._lockstep_servo_due())
            elif pacing == 'realtime':
                self._wait_realtime(executor)
            else:
                self._poll(executor)
            if self._reset_requested:
                continue  # publish the rest state at the same boundary first
            self.hw.advance()
            if self._steps_left:
                self._stepped()
            self._log_rtf()
            if until_sim_time is not None and self.hw.time_ns >= until_sim_time * NS_PER_S:
                return


# SIGINT/SIGTERM only set this flag: an exception raised from a signal handler inside
# rclpy's C++ take (pybind11) comes out as a RuntimeError and a traceback instead.
_STOP = StopFlag()


def main(args=None) -> None:
    # Our own SIGINT/SIGTERM handling: the context stays valid, so the final real-time
    # factor still reaches the log before shutdown.
    try:
        robbit_params.init('sim_node', args, signal_handler_options=SignalHandlerOptions.NO)
    except STARTUP_ERRORS as error:
        startup_failed('sim_node', error, 2)
    stop_on_signals(_STOP)
    node = None
    try:
        try:
            node = SimNode()
            node.check_overrides()
        except (*STARTUP_ERRORS, ValueError) as error:
            startup_failed('sim_node', f'invalid parameters: {error}', 2)
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        node.run(executor)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.stepping = False
            node.gaps.disarm()
            node._log_rtf(final=True)
            if node.latency_summary():
                node.get_logger().info(node.latency_summary())
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
