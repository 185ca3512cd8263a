"""maxon EPOS2 host side for Robbit (docs/hardware.md), ROS-free.

The wire protocol (CRC, framing, object dictionary, test vectors) is ``robbit_protocols.epos2``,
shared with the emulator in ``robbit_sim.emulators``; ``client`` is the pyserial host side,
``device`` the current-mode drive on top of it.
"""

from robbit_protocols.epos2.framing import FRAMING_V1, FRAMING_V2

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
