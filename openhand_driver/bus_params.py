"""The Dynamixel nodes' (hand driver, valve encoder, reset crane) motor and bus parameters,
and opening the bus they name (a device, a pty, or an emulated bus)."""

from __future__ import annotations

from rclpy.node import Node

from openhand_driver.bus import DynamixelBus
from openhand_driver.emulated_bus import EmulatedBus
from openhand_driver.motors import Motor, check_unique_ids
from ros_support.node import declare

EMULATED = "emulated"


def declare_motor(node: Node, default: Motor) -> Motor:
    """Parameters `<joint>.id`, `.direction`, `.zero_offset`, `.lower`, `.upper` of one joint."""
    n = default.name
    return Motor(
        name=n,
        servo_id=declare(node, f"{n}.id", default.servo_id, f"Dynamixel ID of {n}"),
        direction=declare(node, f"{n}.direction", default.direction,
                          "1 or -1: sign from servo counts to joint angle"),
        zero_offset=declare(node, f"{n}.zero_offset", default.zero_offset,
                            "counts at joint angle 0"),
        lower=declare(node, f"{n}.lower", float(default.lower), "rad, lower goal limit"),
        upper=declare(node, f"{n}.upper", float(default.upper), "rad, upper goal limit"),
    )


def open_bus(node: Node, ids: list[int]) -> tuple[DynamixelBus, EmulatedBus | None]:
    """Parameters `port`, `baud`, `latency_timer` and `retries`; opens the bus (with port
    `emulated`, on an emulated bus of servos `ids` started in a thread). Returns the open bus
    and the emulator or None. Raises OSError or ValueError for a port that will not open, and
    ValueError, before opening anything, for an ID given to two joints."""
    check_unique_ids(ids)
    port = declare(node, "port", "/dev/ttyUSB0",
                   f"serial device or pty path of the Dynamixel bus, or '{EMULATED}'")
    baud = declare(node, "baud", 1_000_000, "bus baud rate (bps)")
    latency = declare(node, "latency_timer", 16.0, "ms, the USB adapter's latency timer: "
                      "replies are awaited 2x this + 2 ms beyond their transfer time")
    retries = declare(node, "retries", 2, "extra attempts of a failed transaction")
    emulator = None
    if port == EMULATED:
        emulator = EmulatedBus(ids).start()
        node.get_logger().info(f"emulated Dynamixel bus with ids {ids} on {emulator.path}")
        port = emulator.path
    bus = DynamixelBus(port, baud, retries=retries, latency_ms=latency)
    try:
        bus.open()
    except (OSError, ValueError):
        if emulator is not None:
            emulator.close()
        raise
    return bus, emulator
