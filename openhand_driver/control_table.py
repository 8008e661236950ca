"""The XM430-W350 control table items this project uses (ROBOTIS e-manual, Protocol 2.0).

Addresses below `EEPROM_END` are EEPROM: a servo accepts writes there only while torque is off.
"""

from __future__ import annotations

from dataclasses import dataclass

XM430_W350_MODEL = 1020
EEPROM_END = 64


@dataclass(frozen=True)
class Item:
    """One control table entry: byte address, size in bytes, signedness."""

    address: int
    size: int
    signed: bool = False

    def decode(self, raw: bytes) -> int:
        return int.from_bytes(raw[: self.size], "little", signed=self.signed)

    def encode(self, value: int) -> bytes:
        return int(value).to_bytes(self.size, "little", signed=self.signed)


MODEL_NUMBER = Item(0, 2)
FIRMWARE_VERSION = Item(6, 1)
ID = Item(7, 1)
BAUD_RATE = Item(8, 1)
RETURN_DELAY_TIME = Item(9, 1)  # 2 us units
OPERATING_MODE = Item(11, 1)
HOMING_OFFSET = Item(20, 4, signed=True)
CURRENT_LIMIT = Item(38, 2)
MAX_POSITION_LIMIT = Item(48, 4)
MIN_POSITION_LIMIT = Item(52, 4)
SHUTDOWN = Item(63, 1)
TORQUE_ENABLE = Item(64, 1)
HARDWARE_ERROR_STATUS = Item(70, 1)
BUS_WATCHDOG = Item(98, 1, signed=True)  # 20 ms units; -1 after it expired
GOAL_CURRENT = Item(102, 2, signed=True)
PROFILE_ACCELERATION = Item(108, 4)
PROFILE_VELOCITY = Item(112, 4)
GOAL_POSITION = Item(116, 4, signed=True)
MOVING = Item(122, 1)
PRESENT_CURRENT = Item(126, 2, signed=True)
PRESENT_VELOCITY = Item(128, 4, signed=True)
PRESENT_POSITION = Item(132, 4, signed=True)
PRESENT_INPUT_VOLTAGE = Item(144, 2)  # 0.1 V
PRESENT_TEMPERATURE = Item(146, 1)  # deg C
TABLE_SIZE = 147

# Present current, velocity and position are contiguous: one 10-byte read per servo.
STATE_BLOCK_ADDRESS = PRESENT_CURRENT.address
STATE_BLOCK_SIZE = PRESENT_POSITION.address + PRESENT_POSITION.size - STATE_BLOCK_ADDRESS

MODE_CURRENT = 0
MODE_VELOCITY = 1
MODE_POSITION = 3
MODE_EXTENDED_POSITION = 4
MODE_CURRENT_BASED_POSITION = 5

# Hardware Error Status bits.
HW_INPUT_VOLTAGE = 0x01
HW_OVERHEATING = 0x04
HW_ENCODER = 0x08
HW_ELECTRICAL_SHOCK = 0x10
HW_OVERLOAD = 0x20
HW_ERROR_NAMES = {
    HW_INPUT_VOLTAGE: "input voltage",
    HW_OVERHEATING: "overheating",
    HW_ENCODER: "motor encoder",
    HW_ELECTRICAL_SHOCK: "electrical shock",
    HW_OVERLOAD: "overload",
}


def describe_hardware_error(bits: int) -> str:
    """Human-readable names of the set Hardware Error Status bits ('' when none)."""
    return ", ".join(name for bit, name in HW_ERROR_NAMES.items() if bits & bit)
