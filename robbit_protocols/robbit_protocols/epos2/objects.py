"""EPOS2 object dictionary entries used by Robbit, CiA 402 words and abort codes.

Indices, types and units from docs/hardware.md (the confidence of each
entry is given there; ``[U]`` entries are marked ``unverified`` here too).  ReadObject always
returns 4 data bytes: the upper bytes of a short object are unspecified, so :func:`decode`
masks to the object's size and sign-extends (§1.5).
"""

from __future__ import annotations

from dataclasses import dataclass

_SIZES = {'i8': 1, 'u8': 1, 'i16': 2, 'u16': 2, 'i32': 4, 'u32': 4}


@dataclass(frozen=True)
class ObjectDef:
    name: str
    index: int
    subindex: int
    dtype: str  # i8 u8 i16 u16 i32 u32
    access: str  # 'rw', 'ro', 'wo'
    unit: str = ''
    unverified: bool = False

    @property
    def size(self) -> int:
        return _SIZES[self.dtype]

    @property
    def signed(self) -> bool:
        return self.dtype.startswith('i')

    @property
    def limits(self) -> tuple[int, int]:
        bits = 8 * self.size
        if self.signed:
            return -(1 << (bits - 1)), (1 << (bits - 1)) - 1
        return 0, (1 << bits) - 1

    @property
    def key(self) -> tuple[int, int]:
        return self.index, self.subindex

    def label(self) -> str:
        return f'0x{self.index:04X}/{self.subindex:02X} ({self.name})'


def encode(obj: ObjectDef, value: int) -> bytes:
    """4 data bytes for WriteObject; short objects are zero-padded like maxon does."""
    low, high = obj.limits
    if not low <= value <= high:
        raise ValueError(f'{value} out of range [{low}, {high}] for {obj.label()}')
    raw = value & ((1 << (8 * obj.size)) - 1)
    return raw.to_bytes(obj.size, 'little').ljust(4, b'\x00')


def decode(obj: ObjectDef, data: bytes) -> int:
    """Value of a ReadObject answer: masked to the object size, sign-extended if signed."""
    raw = int.from_bytes(data[: obj.size], 'little')
    if obj.signed and raw & (1 << (8 * obj.size - 1)):
        raw -= 1 << (8 * obj.size)
    return raw


CONTROLWORD = ObjectDef('controlword', 0x6040, 0x00, 'u16', 'rw')
STATUSWORD = ObjectDef('statusword', 0x6041, 0x00, 'u16', 'ro')
MODES_OF_OPERATION = ObjectDef('modes_of_operation', 0x6060, 0x00, 'i8', 'rw')
MODES_OF_OPERATION_DISPLAY = ObjectDef('modes_of_operation_display', 0x6061, 0x00, 'i8', 'ro')
CURRENT_SETTING_VALUE = ObjectDef('current_setting_value', 0x2030, 0x00, 'i16', 'rw', 'mA')
CURRENT_DEMAND_VALUE = ObjectDef(
    'current_demand_value', 0x2031, 0x00, 'i16', 'ro', 'mA', unverified=True
)
CURRENT_ACTUAL_VALUE = ObjectDef('current_actual_value', 0x6078, 0x00, 'i16', 'ro', 'mA')
CURRENT_ACTUAL_AVERAGED = ObjectDef(
    'current_actual_value_averaged', 0x2027, 0x00, 'i16', 'ro', 'mA'
)
VELOCITY_ACTUAL_VALUE = ObjectDef('velocity_actual_value', 0x606C, 0x00, 'i32', 'ro', 'rpm')
VELOCITY_ACTUAL_AVERAGED = ObjectDef(
    'velocity_actual_value_averaged', 0x2028, 0x00, 'i32', 'ro', 'rpm'
)
VELOCITY_SENSOR_ACTUAL = ObjectDef(
    'velocity_sensor_actual_value', 0x6069, 0x00, 'i32', 'ro', 'sensor units', unverified=True
)
POSITION_ACTUAL_VALUE = ObjectDef('position_actual_value', 0x6064, 0x00, 'i32', 'ro', 'counts')
MOTOR_TYPE = ObjectDef('motor_type', 0x6402, 0x00, 'u16', 'rw')
CONTINUOUS_CURRENT_LIMIT = ObjectDef('continuous_current_limit', 0x6410, 0x01, 'u16', 'rw', 'mA')
OUTPUT_CURRENT_LIMIT = ObjectDef('output_current_limit', 0x6410, 0x02, 'u16', 'rw', 'mA')
POLE_PAIR_NUMBER = ObjectDef('pole_pair_number', 0x6410, 0x03, 'u8', 'rw')
MAX_SPEED_CURRENT_MODE = ObjectDef(
    'max_speed_in_current_mode', 0x6410, 0x04, 'u32', 'rw', 'rpm', unverified=True
)
THERMAL_TIME_CONSTANT = ObjectDef(
    'thermal_time_constant_winding', 0x6410, 0x05, 'u16', 'rw', '0.1 s', unverified=True
)
ENCODER_PULSE_NUMBER = ObjectDef(
    'encoder_pulse_number', 0x2210, 0x01, 'u32', 'rw', 'lines/rev', unverified=True
)
SENSOR_TYPE = ObjectDef('sensor_type', 0x2210, 0x02, 'u16', 'rw')
RS232_BAUD_RATE = ObjectDef('rs232_baud_rate', 0x2002, 0x00, 'u16', 'rw', unverified=True)
RS232_FRAME_TIMEOUT = ObjectDef('rs232_frame_timeout', 0x2005, 0x00, 'u16', 'rw', 'ms')
VELOCITY_NOTATION_INDEX = ObjectDef('velocity_notation_index', 0x608B, 0x00, 'i8', 'rw')
ERROR_REGISTER = ObjectDef('error_register', 0x1001, 0x00, 'u8', 'ro')

OBJECTS: tuple[ObjectDef, ...] = tuple(
    value for value in list(globals().values()) if isinstance(value, ObjectDef)
)
BY_KEY: dict[tuple[int, int], ObjectDef] = {obj.key: obj for obj in OBJECTS}
BY_NAME: dict[str, ObjectDef] = {obj.name: obj for obj in OBJECTS}

# Modes of operation (0x6060)
MODE_CURRENT = -3

# Controlword commands the drive sends (CiA 402; maxon DcsCanOpenDriveDef.h)
CW_SHUTDOWN = 0x0006
CW_SWITCH_ON = 0x0007
CW_ENABLE_OPERATION = 0x000F
CW_FAULT_RESET = 0x0080

# Device states (CiA 402) and the statusword the emulator reports for each (docs/hardware.md).
NOT_READY_TO_SWITCH_ON = 'not ready to switch on'
SWITCH_ON_DISABLED = 'switch on disabled'
READY_TO_SWITCH_ON = 'ready to switch on'
SWITCHED_ON = 'switched on'
OPERATION_ENABLED = 'operation enabled'
QUICK_STOP_ACTIVE = 'quick stop active'
FAULT_REACTION_ACTIVE = 'fault reaction active'
FAULT = 'fault'

STATUSWORDS = {
    SWITCH_ON_DISABLED: 0x0140,
    READY_TO_SWITCH_ON: 0x0121,
    SWITCHED_ON: 0x0123,
    OPERATION_ENABLED: 0x0137,
    QUICK_STOP_ACTIVE: 0x0117,
    FAULT: 0x0108,
}


def device_state(statusword: int) -> str:
    """CiA 402 state of a statusword (the maxon masks 0x004F / 0x006F)."""
    if statusword & 0x004F == 0x0000:
        return NOT_READY_TO_SWITCH_ON
    if statusword & 0x004F == 0x0040:
        return SWITCH_ON_DISABLED
    if statusword & 0x004F == 0x000F:
        return FAULT_REACTION_ACTIVE
    if statusword & 0x004F == 0x0008:
        return FAULT
    masked = statusword & 0x006F
    return {
        0x0021: READY_TO_SWITCH_ON,
        0x0023: SWITCHED_ON,
        0x0027: OPERATION_ENABLED,
        0x0007: QUICK_STOP_ACTIVE,
    }.get(masked, f'unknown (statusword 0x{statusword:04X})')


# Abort codes returned in the ErrorCode DWORD (maxon ErrorCode_Definitions.h, docs/hardware.md).
ERR_NONE = 0x00000000
ERR_TOGGLE = 0x05030000
ERR_SDO_TIMEOUT = 0x05040000
ERR_COMMAND_SPECIFIER = 0x05040001
ERR_CRC = 0x05040004
ERR_OUT_OF_MEMORY = 0x05040005
ERR_UNSUPPORTED_ACCESS = 0x06010000
ERR_WRITE_ONLY = 0x06010001
ERR_READ_ONLY = 0x06010002
ERR_OBJECT_DOES_NOT_EXIST = 0x06020000
ERR_PARAMETER_INCOMPATIBLE = 0x06040043
ERR_INTERNAL_INCOMPATIBLE = 0x06040047
ERR_HARDWARE = 0x06060000
# CiA 301 SDO aborts for a service parameter whose length does not fit the object (the EPOS2's
# RS232 commands carry SDO services; these codes are CiA 301's, their use by the EPOS2 on a
# short WriteObject is unverified: docs/hardware.md, checks to make on the robot)
ERR_LENGTH_TOO_HIGH = 0x06070012
ERR_LENGTH_TOO_LOW = 0x06070013
ERR_SUBINDEX_DOES_NOT_EXIST = 0x06090011
ERR_VALUE_RANGE = 0x06090030
ERR_VALUE_TOO_HIGH = 0x06090031
ERR_VALUE_TOO_LOW = 0x06090032
ERR_MAX_LESS_THAN_MIN = 0x06090036
ERR_GENERAL = 0x08000000
ERR_TRANSFER = 0x08000020
ERR_LOCAL_CONTROL = 0x08000021
ERR_WRONG_DEVICE_STATE = 0x08000022
ERR_NODE_ID = 0x0F00FFB9
ERR_NOT_SERVICE_MODE = 0x0F00FFBC
ERR_PASSWORD = 0x0F00FFBE
ERR_ILLEGAL_COMMAND = 0x0F00FFBF
ERR_WRONG_NMT_STATE = 0x0F00FFC0

ABORT_CODES = {
    ERR_NONE: 'no error',
    ERR_TOGGLE: 'toggle bit not alternated',
    ERR_SDO_TIMEOUT: 'SDO protocol timed out',
    ERR_COMMAND_SPECIFIER: 'client/server command specifier not valid',
    ERR_CRC: 'CRC error',
    ERR_OUT_OF_MEMORY: 'out of memory',
    ERR_UNSUPPORTED_ACCESS: 'unsupported access to an object',
    ERR_WRITE_ONLY: 'attempt to read a write-only object',
    ERR_READ_ONLY: 'attempt to write a read-only object',
    ERR_OBJECT_DOES_NOT_EXIST: 'object does not exist',
    ERR_PARAMETER_INCOMPATIBLE: 'general parameter incompatibility',
    ERR_INTERNAL_INCOMPATIBLE: 'general internal incompatibility',
    ERR_HARDWARE: 'access failed due to hardware error',
    ERR_LENGTH_TOO_HIGH: 'data type does not match, length of service parameter too high',
    ERR_LENGTH_TOO_LOW: 'data type does not match, length of service parameter too low',
    ERR_SUBINDEX_DOES_NOT_EXIST: 'subindex does not exist',
    ERR_VALUE_RANGE: 'value range exceeded',
    ERR_VALUE_TOO_HIGH: 'value too high',
    ERR_VALUE_TOO_LOW: 'value too low',
    ERR_MAX_LESS_THAN_MIN: 'max less than min',
    ERR_GENERAL: 'general error',
    ERR_TRANSFER: 'cannot transfer or store',
    ERR_LOCAL_CONTROL: 'local control',
    ERR_WRONG_DEVICE_STATE: 'wrong device state',
    ERR_NODE_ID: 'error in CAN ID / node ID',
    ERR_NOT_SERVICE_MODE: 'not in service mode',
    ERR_PASSWORD: 'password incorrect',
    ERR_ILLEGAL_COMMAND: 'illegal command',
    ERR_WRONG_NMT_STATE: 'wrong NMT state',
}


def abort_text(code: int) -> str:
    return f'0x{code:08X} ({ABORT_CODES.get(code, "unknown abort code")})'
