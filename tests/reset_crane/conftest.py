"""Fixtures: an emulated winch servo on a pty and a `DynamixelWinch` on it."""

from __future__ import annotations

import pytest

from openhand_driver.bus import DynamixelBus
from openhand_driver.emulated_bus import EmulatedBus
from reset_crane.sequence import CraneConfig
from reset_crane.winch import DynamixelWinch, WinchConfig
from tests.openhand_driver.emulation import LATENCY_MS

WINCH_ID = 20
# A short reset (~1.5 s) with the real sequence; the rig's own defaults take ~12 s.
FAST = dict(palm_wound=0.03, palm_window=0.01, lift_speed=0.05, hold_time=0.2,
            start_wound=0.01, lower_speed=0.05, release_speed=0.05)


def fast_config(**overrides) -> CraneConfig:
    return CraneConfig(**{**FAST, **overrides})


@pytest.fixture
def winch_bus():
    with EmulatedBus([WINCH_ID]) as emulator:
        yield emulator


@pytest.fixture
def winch(winch_bus):
    with DynamixelBus(winch_bus.path, latency_ms=LATENCY_MS) as bus:
        w = DynamixelWinch(bus, WinchConfig(servo_id=WINCH_ID))
        assert w.setup() is None
        yield w

