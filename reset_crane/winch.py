"""Winch backends for the reset crane; the Dynamixel one drives a spool on the hand's bus layer.

A winch is anything with `read()` (tether wound in from the rest position in m, current in A),
`engage()`, `command(wound)`, `hold()` and `release()`. `DynamixelWinch` runs a servo in
extended-position (multi-turn) mode with its Current Limit bounding the lifting force; the tether
on a spool of radius r winds in r x angle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

from openhand_driver import control_table as ct
from openhand_driver.bus import DynamixelBus, Reading, ServoSetup
from openhand_driver.faults import Fault, FaultKind
from openhand_driver.motors import RAD_PER_COUNT, amps_to_current_units, current_units_to_amps


@dataclass
class WinchState:
    """One reading of the winch."""

    wound: float  # m of tether wound in from the rest position
    current: float  # A, magnitude
    fault: str = ""  # non-empty when the winch cannot be trusted


class Winch(Protocol):
    def engage(self) -> object: ...  # torque on where it is; None/'' or a fault

    def read(self) -> WinchState: ...

    def command(self, wound: float) -> str: ...  # '' or a fault description

    def hold(self) -> None: ...

    def release(self) -> None: ...


@dataclass
class WinchConfig:
    """The Dynamixel winch: servo, spool and current limit."""

    servo_id: int = 20
    """Dynamixel ID of the winch servo"""
    spool_radius: float = 0.015
    """m, radius of the tether spool"""
    direction: int = 1
    """1 or -1: servo direction that winds the tether in"""
    current_limit: float = 1.2
    """A, Current Limit while the winch runs (bounds the pull)"""


class DynamixelWinch:
    """A winch servo in extended-position mode; the rest position is where `setup` found it."""

    def __init__(self, bus: DynamixelBus, config: WinchConfig | None = None) -> None:
        self.bus = bus
        self.config = config or WinchConfig()
        if self.config.direction not in (1, -1):
            raise ValueError(f"winch direction must be 1 or -1, not {self.config.direction}")
        self._rest_counts: int | None = None
        self._last: Reading | None = None

    @property
    def _metres_per_count(self) -> float:
        return self.config.direction * RAD_PER_COUNT * self.config.spool_radius

    def to_counts(self, wound: float) -> int:
        """Servo position (counts) with `wound` m of tether wound in from rest."""
        if self._rest_counts is None:
            raise RuntimeError("winch not set up")
        return self._rest_counts + round(wound / self._metres_per_count)

    def setup(self) -> Fault | None:
        """Ping, extended-position mode and current limit (torque off), then torque on
        holding the present position, which becomes the rest position (wound = 0)."""
        sid = self.config.servo_id
        setup = ServoSetup(operating_mode=ct.MODE_EXTENDED_POSITION,
                           current_limit=amps_to_current_units(self.config.current_limit))
        fault = self.bus.ping(sid) or next(iter(self.bus.configure(sid, setup)), None)
        if fault:
            return fault
        present, fault = self.bus.read(sid, ct.PRESENT_POSITION)
        if fault:
            return fault
        self._rest_counts = present
        return self.engage()

    def engage(self) -> Fault | None:
        """Torque on, holding the present position (set up first if that has not succeeded
        yet, e.g. the winch was off when the node started)."""
        if self._rest_counts is None:
            return self.setup()
        sid = self.config.servo_id
        present, fault = self.bus.read(sid, ct.PRESENT_POSITION)
        if fault:
            return fault
        return self.bus.write(sid, ct.GOAL_POSITION, present) or self.bus.set_torque(sid, True)

    def read(self) -> WinchState:
        sid = self.config.servo_id
        if self._rest_counts is None:
            return WinchState(math.nan, 0.0, "winch not set up")
        result = self.bus.read_states([sid])[sid]
        if isinstance(result, Fault):
            return WinchState(math.nan, 0.0, str(result))
        self._last = result
        state = WinchState((result.position - self._rest_counts) * self._metres_per_count,
                           abs(current_units_to_amps(result.current)))
        if result.alert:
            health, fault = self.bus.read_health(sid)
            state.fault = str(fault or Fault(FaultKind.HARDWARE, sid, ct.describe_hardware_error(
                health.hardware_error)))
        return state

    def command(self, wound: float) -> str:
        """Goal: `wound` m of tether wound in from rest; '' or why it failed."""
        if self._rest_counts is None or not math.isfinite(wound):
            return f"refused winch goal {wound}"
        fault = self.bus.write(self.config.servo_id, ct.GOAL_POSITION, self.to_counts(wound))
        return str(fault) if fault else ""

    def hold(self) -> None:
        """Stop where it is (goal := last present position)."""
        if self._last is not None:
            self.bus.write(self.config.servo_id, ct.GOAL_POSITION, self._last.position)

    def release(self) -> None:
        """Torque off: the tether is free."""
        self.bus.set_torque(self.config.servo_id, False)
