"""maxon EPOS2 serial protocol for Robbit (research hardware_protocols.md §1), ROS-free.

``crc`` / ``framing`` / ``objects`` are pure and shared with the emulator in
``robbit_sim.emulators``; ``client`` is the pyserial host side, ``device`` the current-mode
drive on top of it.
"""

from .client import (
    Epos2Client,
    Epos2CrcError,
    Epos2DeviceError,
    Epos2Error,
    Epos2LinkError,
    Epos2NackError,
    Epos2ProtocolError,
    Epos2TimeoutError,
)
from .device import Epos2Device, Epos2Feedback, Epos2StateError
from .framing import FRAMING_V1, FRAMING_V2

__all__ = [
    'FRAMING_V1',
    'FRAMING_V2',
    'Epos2Client',
    'Epos2CrcError',
    'Epos2Device',
    'Epos2DeviceError',
    'Epos2Error',
    'Epos2Feedback',
    'Epos2LinkError',
    'Epos2NackError',
    'Epos2ProtocolError',
    'Epos2StateError',
    'Epos2TimeoutError',
]
