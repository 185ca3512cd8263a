"""EPOS2 in current (torque) mode: CiA 402 bring-up, the cyclic exchange, safe stop.

Research hardware_protocols.md §1.9-§1.10: bring-up reads the statusword, resets a fault
(controlword 0x0080), selects current mode (0x6060 = -3, checked in 0x6061), writes 0 mA, then
walks the controlword sequence 0x0006 -> 0x0007 -> 0x000F, waiting for each state.  One
:meth:`Epos2Device.cycle` writes the current setpoint (0x2030, mA) and reads velocity,
position, current and statusword.  Any error in a cycle, and :meth:`shutdown`, write 0 mA
first: the RS232 link has no heartbeat, so an EPOS2 that is not told otherwise keeps the last
current.
"""

from __future__ import annotations

import time
from typing import NamedTuple

from robbit_control.seams import RateMeter
from robbit_protocols.epos2 import objects as od

from .client import Epos2Client, Epos2Error, Epos2LinkError


class Epos2StateError(Epos2Error):
    """The drive is not (or no longer) in operation enabled / current mode."""


class Epos2Feedback(NamedTuple):
    position_counts: int  # 0x6064, motor side
    velocity_rpm: int  # 0x2028 (default) or 0x606C, motor side
    current_ma: int  # 0x2027 (default) or 0x6078
    statusword: int  # 0x6041


class Epos2Device:
    """Current-mode EPOS2 on top of an :class:`Epos2Client`.

    ``max_current_ma`` clamps every setpoint; ``state_timeout`` bounds each wait for a CiA 402
    state during bring-up [s].  ``velocity_object`` / ``current_object`` choose the averaged
    (default, what HwMotorFeedback carries) or the instantaneous objects.
    """

    def __init__(
        self,
        client: Epos2Client,
        max_current_ma: int = 5000,
        velocity_object: od.ObjectDef = od.VELOCITY_ACTUAL_AVERAGED,
        current_object: od.ObjectDef = od.CURRENT_ACTUAL_AVERAGED,
        state_timeout: float = 1.0,
        state_poll: float = 0.005,
        rate_window: int = 50,
    ) -> None:
        self.client = client
        self.max_current_ma = int(max_current_ma)
        self.velocity_object = velocity_object
        self.current_object = current_object
        self.state_timeout = state_timeout
        self.state_poll = state_poll
        self.enabled = False
        self.fault = ''
        self.current_setpoint_ma = 0
        self.last_feedback: Epos2Feedback | None = None
        self.cycles = 0
        self.last_cycle_duration = 0.0
        self._cycle_starts = RateMeter(rate_window)

    # ------------------------------------------------------------------ bring-up
    def bring_up(self) -> None:
        """Reach operation enabled in current mode with 0 mA; raises Epos2Error with the step."""
        self.enabled = False
        try:
            self.client.open()
            statusword = self.client.read_object(od.STATUSWORD)
            if od.device_state(statusword) in (od.FAULT, od.FAULT_REACTION_ACTIVE):
                self.client.write_object(od.CONTROLWORD, od.CW_FAULT_RESET)
                self._wait_state((od.SWITCH_ON_DISABLED,), 'fault reset')
            self.client.write_object(od.MODES_OF_OPERATION, od.MODE_CURRENT)
            mode = self.client.read_object(od.MODES_OF_OPERATION_DISPLAY)
            if mode != od.MODE_CURRENT:
                raise Epos2StateError(f'modes of operation display is {mode}, -3 expected')
            self.client.write_object(od.CURRENT_SETTING_VALUE, 0)
            self.current_setpoint_ma = 0
            self.client.write_object(od.CONTROLWORD, od.CW_SHUTDOWN)
            self._wait_state((od.READY_TO_SWITCH_ON,), 'shutdown (0x0006)')
            self.client.write_object(od.CONTROLWORD, od.CW_SWITCH_ON)
            self._wait_state((od.SWITCHED_ON,), 'switch on (0x0007)')
            self.client.write_object(od.CONTROLWORD, od.CW_ENABLE_OPERATION)
            self._wait_state((od.OPERATION_ENABLED,), 'enable operation (0x000F)')
        except Epos2Error as exc:
            self._fail(exc, 'bring-up')
            raise
        self.fault = ''
        self.enabled = True
        self._cycle_starts.clear()

    def _wait_state(self, wanted: tuple[str, ...], step: str) -> int:
        deadline = time.monotonic() + self.state_timeout
        while True:
            statusword = self.client.read_object(od.STATUSWORD)
            state = od.device_state(statusword)
            if state in wanted:
                return statusword
            if time.monotonic() > deadline:
                raise Epos2StateError(
                    f'after {step}: state {state} (statusword 0x{statusword:04X}), '
                    f'{" or ".join(wanted)} expected within {self.state_timeout:.1f} s'
                )
            time.sleep(self.state_poll)

    # ------------------------------------------------------------------ cyclic
    def cycle(self, current_ma: float) -> Epos2Feedback:
        """Write the current setpoint [mA, clamped], read the feedback; one control cycle.

        On any error the current is set to zero (best effort), ``fault`` holds the message,
        ``enabled`` turns false and the error is raised; :meth:`recover` brings it back.
        """
        if not self.enabled:
            raise Epos2StateError(f'EPOS2 not enabled: {self.fault or "bring_up() first"}')
        start = time.perf_counter()
        self._cycle_starts.tick(start)
        setpoint = max(-self.max_current_ma, min(self.max_current_ma, round(current_ma)))
        client = self.client
        try:
            client.write_object(od.CURRENT_SETTING_VALUE, setpoint)
            self.current_setpoint_ma = setpoint
            feedback = Epos2Feedback(
                position_counts=client.read_object(od.POSITION_ACTUAL_VALUE),
                velocity_rpm=client.read_object(self.velocity_object),
                current_ma=client.read_object(self.current_object),
                statusword=client.read_object(od.STATUSWORD),
            )
            state = od.device_state(feedback.statusword)
            if state != od.OPERATION_ENABLED:
                raise Epos2StateError(
                    f'drive left operation enabled: {state} '
                    f'(statusword 0x{feedback.statusword:04X})'
                )
        except Epos2Error as exc:
            self._fail(exc, 'cycle')
            raise
        self.last_feedback = feedback
        self.cycles += 1
        self.last_cycle_duration = time.perf_counter() - start
        return feedback

    @property
    def cycle_rate(self) -> float:
        """Achieved cycle rate over the last ``rate_window`` cycles [Hz] (0 until measured)."""
        return self._cycle_starts.rate

    # ------------------------------------------------------------------ stopping
    def zero_current(self) -> bool:
        """Write 0 mA with one quick attempt; True if the EPOS2 acknowledged it."""
        self.current_setpoint_ma = 0
        if not self.client.is_open:
            return False
        try:
            self.client.write_object(od.CURRENT_SETTING_VALUE, 0, retries=1)
        except Epos2Error:
            return False
        return True

    def _fail(self, exc: Epos2Error, during: str) -> None:
        self.enabled = False
        zeroed = False if isinstance(exc, Epos2LinkError) else self.zero_current()
        note = 'zero current written' if zeroed else 'zero current NOT confirmed (link down)'
        self.fault = f'{during}: {exc}; {note}'

    def shutdown(self) -> bool:
        """0 mA, then controlword 0x0006 (shutdown); True if both were acknowledged."""
        self.enabled = False
        zeroed = self.zero_current()
        try:
            if self.client.is_open:
                self.client.write_object(od.CONTROLWORD, od.CW_SHUTDOWN, retries=1)
            else:
                return False
        except Epos2Error:
            return False
        return zeroed

    def close(self) -> None:
        try:
            self.shutdown()
        finally:
            self.client.close()

    def recover(self) -> None:
        """Reopen the port and bring the drive up again (after a fault or a disconnect)."""
        self.client.reopen()
        self.bring_up()

    def __enter__(self) -> Epos2Device:
        self.bring_up()
        return self

    def __exit__(self, *exc) -> None:
        self.close()
