"""What every serial link of the drivers shares (the EPOS2 client, the servo client), ROS-free."""

from __future__ import annotations

import contextlib
import sys
import termios

import serial

# A port that cannot be opened or was lost (unplugged adapter, closed pty, bad ioctl).
PORT_ERRORS = (serial.SerialException, OSError, termios.error)
GIL_SWITCH_INTERVAL = 0.0005  # [s]


def prefer_io_threads() -> None:
    """Shorten the GIL switch interval (CPython default 5 ms) for the link threads.

    The node's executor thread runs Python callbacks at 1-2 kHz (/clock, setpoints); a link
    thread woken by a byte waits up to one switch interval for the GIL, at every turnaround
    (20 per EPOS2 cycle over RS232 V1). 0.5 ms keeps that wait below the wire time.
    """
    if sys.getswitchinterval() > GIL_SWITCH_INTERVAL:
        sys.setswitchinterval(GIL_SWITCH_INTERVAL)


class SerialPortOwner:
    """The port-holding half of a serial client: ``self._serial`` (None while closed),
    ``close()`` that never raises, ``is_open`` and ``with client:`` (open, then close)."""

    _serial = None  # the subclass's open() sets it

    def close(self) -> None:
        ser, self._serial = self._serial, None
        if ser is not None:
            with contextlib.suppress(*PORT_ERRORS):
                ser.close()

    @property
    def is_open(self) -> bool:
        return self._serial is not None

    def __enter__(self):
        self.open()
        return self

    def __exit__(self, *exc) -> None:
        self.close()
