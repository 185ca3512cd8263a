"""Arduino + brake servo emulator: the line protocol of ``robbit_protocols.servo_line`` on a pty.

What the emulator models (docs/hardware.md, "Servo line protocol" and "Emulators"):

* the sketch: a 32-byte line buffer, the same grammar and replies as
  ``firmware/robbit_servo/robbit_servo.ino``, ``millis()`` since boot, a reply after
  ``loop_latency``;
* the reset when the host opens the port (DTR on an Uno): input is lost for ``boot_time``,
  then the servo goes to the safe state and ``READY`` is printed; ``reset_on_open=False``
  models a board that does not reset;
* the servo frame: a new pulse width takes effect at the next 20 ms frame; at that moment
  ``on_pulse(pulse_us)`` is called - the ROS node publishes it on hw/servo/command and the
  sim models the travel.  :class:`ServoHorn` (rate-limited angle; not
  ``robbit_sim.devices.ServoModel``, the sim's own servo) is for ROS-free use; do not stack it
  on the sim's servo model.

Faults on demand: ``delay``, ``drop_reply``, ``garble`` (a damaged reply line),
``corrupt_rx`` (a damaged command line), ``reset`` (a brown-out reboot), and on the
emulator ``disconnect`` / ``reconnect``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from robbit_protocols.servo_line import (
    MAX_LINE,
    GrammarError,
    format_err,
    format_ok,
    format_ready,
    parse_command,
)

from .pty_server import PtyDevice, PtyServer
from .scheduler import Scheduler


class ServoHorn:
    """Servo horn angle as a rate-limited response to the pulse width (no load, no overshoot).

    1000-2000 us map to 0-180 deg (Parallax, docs/hardware.md); ``speed_deg_s`` 315.79 is
    60 deg per 0.19 s, an unverified figure [U].
    """

    def __init__(
        self,
        speed_deg_s: float = 315.79,
        us_min: int = 1000,
        us_max: int = 2000,
        initial_us: int = 1500,
    ) -> None:
        self.speed = speed_deg_s
        self.us_min, self.us_max = us_min, us_max
        self._angle = self.angle_of(initial_us)
        self._target = self._angle
        self._t = 0.0

    def angle_of(self, pulse_us: int) -> float:
        return 180.0 * (pulse_us - self.us_min) / (self.us_max - self.us_min)

    def command(self, pulse_us: int, now: float) -> None:
        self._angle = self.angle(now)
        self._target, self._t = self.angle_of(pulse_us), now

    def angle(self, now: float) -> float:
        step = self.speed * max(0.0, now - self._t)
        error = self._target - self._angle
        return (
            self._target if abs(error) <= step else self._angle + step * (1 if error > 0 else -1)
        )


@dataclass
class ArduinoStats:
    commands: int = 0
    errors: int = 0
    boots: int = 0
    lost_during_boot: int = 0


class ArduinoServoCore:
    """The sketch, pure (bytes in / bytes out, time passed in); see the module docstring."""

    def __init__(
        self,
        on_pulse: Callable[[int], None] | None = None,
        version: str = '1.0',
        pulse_min: int = 1000,
        pulse_max: int = 2000,
        engage_us: int = 1900,
        release_us: int = 1100,
        safe_engaged: bool = False,
        boot_time: float = 0.5,
        reset_on_open: bool = True,
        loop_latency: float = 0.0002,
        frame_period: float = 0.020,
        baud: int | None = None,
        servo: ServoHorn | None = None,
    ) -> None:
        self.on_pulse = on_pulse
        self.version = version
        self.pulse_min, self.pulse_max = pulse_min, pulse_max
        self.engage_us, self.release_us = engage_us, release_us
        self.safe_engaged = safe_engaged
        self.boot_time = boot_time
        self.reset_on_open = reset_on_open
        self.loop_latency = loop_latency
        self.frame_period = frame_period
        self.servo = servo or ServoHorn(us_min=pulse_min, us_max=pulse_max)
        self.out = Scheduler(baud)
        self.stats = ArduinoStats()
        self.pulse_us = release_us  # what the sketch commands
        self.output_pulse_us = 0  # what the servo pin currently carries (0: detached)
        self.state = 'R'
        self._line = bytearray()
        self._overflow = False
        self._boot_start = 0.0
        self._booted_at = 0.0
        self._faults = {'delay': 0, 'drop_reply': 0, 'garble': 0, 'corrupt_rx': 0}
        self._delay = 0.0
        self._pending = (0.0, 0)
        self.reset(0.0, announce=False)

    # ------------------------------------------------------------------ faults
    def delay(self, seconds: float, count: int = 1) -> None:
        self._delay = seconds
        self._faults['delay'] += count

    def drop_reply(self, count: int = 1) -> None:
        self._faults['drop_reply'] += count

    def garble(self, count: int = 1) -> None:
        self._faults['garble'] += count

    def corrupt_rx(self, count: int = 1) -> None:
        self._faults['corrupt_rx'] += count

    def _take(self, name: str) -> bool:
        if self._faults[name] > 0:
            self._faults[name] -= 1
            return True
        return False

    # ------------------------------------------------------------------ boot
    def reset(self, now: float, announce: bool = True) -> None:
        """Reboot: lose input for ``boot_time``, go to the safe state, print READY."""
        self.stats.boots += 1
        self.out.clear_bytes()
        self._line.clear()
        self._overflow = False
        self._boot_start = now
        self._booted_at = now + self.boot_time
        self.output_pulse_us = 0  # pin detached while the bootloader runs
        self.out.call(lambda: self._boot_done(now + self.boot_time, announce), self._booted_at)

    def _boot_done(self, now: float, announce: bool) -> None:
        self._set_pulse(self.engage_us if self.safe_engaged else self.release_us, now)
        if announce:
            self.out.send(format_ready(self.version, self.pulse_min, self.pulse_max), now)

    def millis(self, now: float) -> int:
        return int((now - self._boot_start) * 1000) & 0xFFFFFFFF

    # ------------------------------------------------------------------ core interface
    def host_opened(self, now: float) -> None:
        if self.reset_on_open:
            self.reset(now)

    def host_closed(self, now: float) -> None:
        pass

    def next_due(self) -> float | None:
        return self.out.next_due()

    def transmit(self, now: float) -> bytes:
        return self.out.pop_due(now)

    def receive(self, data: bytes, now: float) -> None:
        if now < self._booted_at:
            self.stats.lost_during_boot += len(data)
            return
        for byte in data:
            if byte == 0x0A:
                line, overflow = bytes(self._line), self._overflow
                self._line.clear()
                self._overflow = False
                self._handle(line, overflow, now)
            elif byte == 0x0D:
                continue
            elif len(self._line) < MAX_LINE:
                self._line.append(byte)
            else:
                self._overflow = True

    # ------------------------------------------------------------------ sketch
    def _handle(self, raw: bytes, overflow: bool, now: float) -> None:
        if overflow:
            self._reply(format_err(None, 'OVERFLOW'), now)
            self.stats.errors += 1
            return
        if self._take('corrupt_rx'):
            raw = bytes(b if b == 0x20 else 0x3F for b in raw)  # every character -> '?'
        try:
            command = parse_command(raw.decode('ascii', 'replace'))
        except GrammarError as exc:
            self.stats.errors += 1
            self._reply(format_err(exc.seq, exc.code), now)
            return
        self.stats.commands += 1
        if command.verb == 'B':
            self._set_pulse(self.engage_us if command.args[0] else self.release_us, now)
        elif command.verb == 'W':
            self._set_pulse(max(self.pulse_min, min(self.pulse_max, command.args[0])), now)
        self._reply(format_ok(command.seq, self.state, self.pulse_us, self.millis(now)), now)

    def _set_pulse(self, pulse_us: int, now: float) -> None:
        self.pulse_us = pulse_us
        self.state = (
            'E' if pulse_us == self.engage_us else 'R' if pulse_us == self.release_us else 'U'
        )
        frames = (now - self._boot_start) / self.frame_period
        next_frame = self._boot_start + (int(frames) + 1) * self.frame_period
        self._pending = (next_frame, pulse_us)
        self.out.call(lambda: self._pulse_out(pulse_us, next_frame), next_frame)

    def _pulse_out(self, pulse_us: int, frame: float) -> None:
        if self._pending[0] == frame and self._pending[1] != pulse_us:
            return  # superseded by a later command for the same servo frame
        self.output_pulse_us = pulse_us
        self.servo.command(pulse_us, frame)
        if self.on_pulse is not None:
            self.on_pulse(pulse_us)

    def _reply(self, line: bytes, now: float) -> None:
        if self._take('drop_reply'):
            return
        if self._take('garble'):
            line = line[:2] + b'#' + line[3:]
        delay = self.loop_latency + (self._delay if self._take('delay') else 0.0)
        self.out.send(line, now + delay)


class ArduinoEmulator(PtyDevice):
    """The Arduino sketch on a pseudo-terminal; resets when the host opens the port.

    ``ArduinoEmulator(on_pulse=f)``: ``f(pulse_us: int)`` is called from the emulator thread
    when a new pulse width reaches the servo pin (next 20 ms frame).  Other keyword options go
    to :class:`ArduinoServoCore`.
    """

    def __init__(
        self,
        on_pulse: Callable[[int], None] | None = None,
        link: str | None = None,
        **core_options,
    ) -> None:
        self.core = ArduinoServoCore(on_pulse=on_pulse, **core_options)
        self.server = PtyServer(self.core, link=link, detect_open=True, name='arduino-emulator')

    @property
    def output_pulse_us(self) -> int:
        with self.server.lock:
            return self.core.output_pulse_us

    def servo_angle(self) -> float:
        with self.server.lock:
            return self.core.servo.angle(self.server.clock())

    def _locked(name):  # noqa: N805 - small helper for the thread-safe fault wrappers
        def call(self, *args, **kwargs):
            with self.server.lock:
                return getattr(self.core, name)(*args, **kwargs)

        call.__name__ = name
        call.__doc__ = getattr(ArduinoServoCore, name).__doc__
        return call

    delay = _locked('delay')
    drop_reply = _locked('drop_reply')
    garble = _locked('garble')
    corrupt_rx = _locked('corrupt_rx')
    del _locked

    def reset(self) -> None:
        """Reboot the board now (a brown-out), as if the reset line had been pulsed."""
        with self.server.lock:
            self.core.reset(self.server.clock())
