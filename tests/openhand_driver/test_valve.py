"""`ValveEncoder` over the emulated bus: multi-turn angle while turned from outside, homing."""

from __future__ import annotations

import math
import time

import pytest

from openhand_driver.bus import DynamixelBus
from openhand_driver.emulated_bus import EmulatedBus
from openhand_driver.motors import COUNTS_PER_REV, RAD_PER_COUNT, Motor
from openhand_driver.valve import ValveConfig, ValveEncoder
from tests.openhand_driver.emulation import LATENCY_MS
from tests.ros_helpers import wait_until


@pytest.fixture
def valve_bus():
    with EmulatedBus([1]) as emulator, DynamixelBus(emulator.path, latency_ms=LATENCY_MS) as bus:
        yield emulator, bus


def _true_angle(emulator, start: float) -> float:
    with emulator.lock:
        emulator.servo(1).advance(time.monotonic())
        return (emulator.servo(1).position - start) * RAD_PER_COUNT


def test_unwrapped_angle_follows_several_turns_both_ways(valve_bus):
    emulator, bus = valve_bus
    valve = ValveEncoder(bus, Motor("valve", 1), log=lambda _: None)
    assert valve.setup() is None
    start = emulator.servo(1).position
    first = valve.read(time.monotonic()).angle
    # 3 turns/s until 2.5 turns up, then 4 turns/s back to 1.5 turns below the start: the turns
    # are conditions, not durations, so a loaded machine only makes the test slower
    for speed, bound in ((3 * COUNTS_PER_REV, 5 * math.pi), (-4 * COUNTS_PER_REV, -3 * math.pi)):
        with emulator.lock:
            emulator.servo(1).external_velocity = speed

        def reached(bound: float = bound, speed: float = speed) -> bool:
            angle = _true_angle(emulator, start)
            return valve.read(time.monotonic()) is not None and (angle - bound) * speed > 0

        wait_until(reached, 30, 0.02, "the valve to turn")
    with emulator.lock:
        emulator.servo(1).external_velocity = 0.0
    reading = valve.read(time.monotonic())
    turned = _true_angle(emulator, start)
    assert turned < -3 * math.pi
    assert reading.angle - first == pytest.approx(turned, abs=0.01)


def test_home_engages_torque_drives_to_the_start_angle_and_releases(valve_bus):
    emulator, bus = valve_bus
    config = ValveConfig(home_angle=1.0, home_timeout=5.0)
    valve = ValveEncoder(bus, Motor("valve", 1), config, log=lambda _: None)
    assert valve.setup() is None
    assert valve.request_home(time.monotonic()) == (True, "homing")
    assert emulator.servo(1).torque_on
    wait_until(lambda: valve.read(time.monotonic()) and valve.home_done.is_set(), 10, 0.02,
               "homing to finish")
    ok, message = valve.home_result
    assert ok, message
    assert valve.last.angle == pytest.approx(1.0, abs=config.home_tolerance + 1e-3)
    assert not emulator.servo(1).torque_on


def test_home_times_out_against_an_obstacle(valve_bus):
    emulator, bus = valve_bus
    valve = ValveEncoder(bus, Motor("valve", 1), ValveConfig(home_angle=1.0, home_timeout=0.3),
                         log=lambda _: None)
    valve.setup()
    with emulator.lock:
        emulator.servo(1).obstacle = emulator.servo(1).position - 50
    valve.request_home(time.monotonic())
    wait_until(lambda: valve.read(time.monotonic()) and valve.home_done.is_set(), 10, 0.02,
               "homing to give up")
    ok, message = valve.home_result
    assert not ok and "timed out" in message
    assert not emulator.servo(1).torque_on


def test_a_silent_valve_is_a_fault_not_a_crash(valve_bus):
    emulator, bus = valve_bus
    valve = ValveEncoder(bus, Motor("valve", 1), log=lambda _: None)
    valve.setup()
    emulator.servo(1).faults.vanished = True
    assert valve.read(time.monotonic()) is None
    assert valve.report().level == 2 and "missing" in valve.report().message
