"""The XM430-W210-T's control table and the Protocol 2.0 status errors it reports.

One copy for both sides of the bus: the driver (:mod:`.motors`) and the emulator
(:mod:`.dynamixel_bus`) read and write the same addresses, so a wrong address cannot pass the
tests by being wrong in both places alike. Values from the ROBOTIS e-Manual (XM430-W210-T,
Protocol 2.0).
"""

from __future__ import annotations

__all__ = [
    "ERR_ACCESS",
    "ERR_ALERT",
    "ERR_CRC",
    "ERR_DATA_RANGE",
    "ERR_INSTRUCTION",
    "EXTENDED_POSITION",
    "GOAL_RANGE",
    "HARDWARE_ERRORS",
    "POSITION_MODE",
    "TICKS_PER_TURN",
    "VELOCITY_UNIT_RPM",
    "XM430",
]


class XM430:
    """Control-table addresses of the XM430 (e-Manual), and its model number."""

    MODEL = 1030
    MODEL_NUMBER = 0  # 2 bytes
    OPERATING_MODE = 11  # 1 byte: 3 position, 4 extended position
    TORQUE_ENABLE = 64  # 1 byte
    HARDWARE_ERROR_STATUS = 70  # 1 byte: bit 0 voltage, 2 heat, 3 encoder, 4 shock, 5 overload
    PROFILE_ACCELERATION = 108  # 4 bytes
    PROFILE_VELOCITY = 112  # 4 bytes, 0.229 rpm per unit
    GOAL_POSITION = 116  # 4 bytes, signed ticks (4096 per turn)
    PRESENT_POSITION = 132  # 4 bytes, signed ticks
    TABLE_SIZE = 147


#: Operating modes (address 11): position (the factory default) and extended position.
POSITION_MODE = 3
EXTENDED_POSITION = 4
#: Encoder ticks per output-shaft turn.
TICKS_PER_TURN = 4096
#: Goal position range of the XM430 in extended position mode (+-256 turns), ticks.
GOAL_RANGE = 1_048_575
#: Profile velocity unit, rpm.
VELOCITY_UNIT_RPM = 0.229

#: Status packet error numbers (the low 7 bits of the error byte).
ERR_INSTRUCTION, ERR_CRC, ERR_DATA_RANGE, ERR_ACCESS = 0x02, 0x03, 0x04, 0x07
#: Status packet error bit: Hardware Error Status is not zero (the motor is in shutdown).
ERR_ALERT = 0x80
#: Hardware Error Status bits (address 70).
HARDWARE_ERRORS = {
    0: "input voltage",
    2: "overheating",
    3: "motor encoder",
    4: "electrical shock",
    5: "overload",
}
