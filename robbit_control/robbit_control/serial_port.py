"""What every serial link of the drivers shares (the EPOS2 client, the servo client), ROS-free."""

from __future__ import annotations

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
