"""Fixtures: an emulated XM430 bus on a pty, and dynamixel-sdk or `DynamixelBus` clients of it."""

from __future__ import annotations

import dynamixel_sdk as sdk
import pytest

from openhand_driver.bus import DynamixelBus, Port
from openhand_driver.emulated_bus import EmulatedBus
from tests.openhand_driver.emulation import LATENCY_MS

HAND_IDS = [10, 11, 12, 13]


@pytest.fixture
def emulator():
    with EmulatedBus(HAND_IDS) as bus:
        yield bus


@pytest.fixture
def sdk_port(emulator):
    """(PortHandler, PacketHandler) of dynamixel-sdk, opened on the emulator's pty (the port
    only widens the reply timeout, see `LATENCY_MS`)."""
    port = Port(emulator.path, LATENCY_MS)
    assert port.openPort() and port.setBaudRate(1_000_000)
    yield port, sdk.PacketHandler(2.0)
    port.closePort()


@pytest.fixture
def bus(emulator):
    with DynamixelBus(emulator.path, latency_ms=LATENCY_MS) as dxl:
        yield dxl
