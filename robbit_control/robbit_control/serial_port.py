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
    """The port-holding half of a serial client: ``port`` (a device path or a pyserial URL:
    ``socket://``, ``spy://``, ``loop://``), ``baud``, ``self._serial`` (None while closed),
    ``_open_port()``, ``close()`` that never raises, ``is_open`` and ``with client:`` (open,
    then close). ``serial_factory`` replaces ``serial.serial_for_url`` (tests only)."""

    _serial = None  # the subclass's open() sets it

    def __init__(self, port: str, baud: int, serial_factory=None) -> None:
        self.port = port
        self.baud = baud
        self._factory = serial_factory or serial.serial_for_url
        self._serial = None

    def _open_port(self, error: type[Exception], device: str, **settings):
        """A new 8N1 port without flow control (``settings``: pyserial's timeouts); ``error``
        naming the ``device`` when it cannot be opened."""
        try:
            return self._factory(
                self.port,
                baudrate=self.baud,
                bytesize=8,
                parity='N',
                stopbits=1,
                xonxoff=False,
                rtscts=False,
                **settings,
            )
        except (serial.SerialException, OSError, ValueError) as exc:
            raise error(f'cannot open {device} port {self.port}: {exc}') from exc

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
