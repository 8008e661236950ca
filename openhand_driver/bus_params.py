"""The Dynamixel nodes' (hand driver, valve encoder, reset crane) motor and bus parameters,
and opening the bus they name (a device, a pty, or an emulated bus)."""

from __future__ import annotations

from dataclasses import dataclass

from rclpy.node import Node

from openhand_driver.bus import DynamixelBus
from openhand_driver.emulated_bus import EmulatedBus
from openhand_driver.motors import Motor, check_unique_ids
from ros_support.node import declare_config

EMULATED = "emulated"


@dataclass
class MotorParams:
    """One joint's parameters `<joint>.id`, `.direction`, ... (defaults: the joint's `Motor`)."""

    id: int
    """Dynamixel ID of the joint's servo"""
    direction: int
    """1 or -1: sign from servo counts to joint angle"""
    zero_offset: int
    """counts at joint angle 0"""
    lower: float
    """rad, lower goal limit"""
    upper: float
    """rad, upper goal limit"""


@dataclass
class BusConfig:
    """The bus of a Dynamixel node."""

    port: str = "/dev/ttyUSB0"
    """serial device or pty path of the Dynamixel bus, or 'emulated'"""
    baud: int = 1_000_000
    """bus baud rate (bps)"""
    latency_timer: float = 16.0
    """ms, the USB adapter's latency timer: replies are awaited 2x this + 2 ms beyond their
    transfer time"""
    retries: int = 2
    """extra attempts of a failed transaction"""


def declare_motor(node: Node, default: Motor) -> Motor:
    """The parameters (MotorParams) of one joint, with `default`'s values as defaults."""
    n = default.name
    p = declare_config(node, MotorParams, f"{n}.", MotorParams(
        default.servo_id, default.direction, default.zero_offset, float(default.lower),
        float(default.upper)))
    return Motor(n, p.id, p.direction, p.zero_offset, p.lower, p.upper)


def open_bus(node: Node, ids: list[int]) -> tuple[DynamixelBus, EmulatedBus | None]:
    """The BusConfig parameters; opens the bus (with port `emulated`, on an emulated bus of
    servos `ids` started in a thread). Returns the open bus and the emulator or None. Raises
    OSError or ValueError for a port that will not open, and ValueError, before opening
    anything, for an ID given to two joints."""
    check_unique_ids(ids)
    cfg = declare_config(node, BusConfig)
    port, emulator = cfg.port, None
    if port == EMULATED:
        emulator = EmulatedBus(ids).start()
        node.get_logger().info(f"emulated Dynamixel bus with ids {ids} on {emulator.path}")
        port = emulator.path
    bus = DynamixelBus(port, baud=cfg.baud, retries=cfg.retries, latency_ms=cfg.latency_timer)
    try:
        bus.open()
    except (OSError, ValueError):
        if emulator is not None:
            emulator.close()
        raise
    return bus, emulator
