"""`HandController` over the emulated bus: goals, limits, load protection, watchdog, faults."""

from __future__ import annotations

import math
import time

import pytest

from openhand_driver import control_table as ct
from openhand_driver.faults import FaultKind
from openhand_driver.hand_controller import HandConfig, HandController
from openhand_driver.motors import JOINT_NAMES, default_hand
from tests.ros_helpers import wait_until

ID = {m.name: m.servo_id for m in default_hand()}


def make_hand(bus, **config) -> HandController:
    hand = HandController(bus, default_hand(), HandConfig(**config), log=lambda _: None)
    assert hand.setup() == []
    assert hand.enable(True, time.monotonic())[0]
    return hand


def run_until(hand, cond, timeout=10.0, what="condition"):
    def step():
        hand.cycle(time.monotonic())
        return cond()
    return wait_until(step, timeout, 0.01, what)


def test_commands_move_the_motors_to_clipped_goals(bus, emulator):
    hand = make_hand(bus)
    motors = {m.name: m for m in default_hand()}
    goals = [0.5, -0.5, 2.0, 9.0]  # pair below its lower limit, thumb above its upper limit
    ok, note = hand.command(list(JOINT_NAMES), goals, time.monotonic())
    assert ok and "pair" in note and "thumb" in note
    expected = {n: motors[n].to_counts(min(max(g, motors[n].lower), motors[n].upper))
                for n, g in zip(JOINT_NAMES, goals, strict=True)}
    run_until(hand, lambda: all(abs(emulator.register(ID[n], ct.PRESENT_POSITION) - c) <= 2
                                for n, c in expected.items()), what="all joints at their goals")
    state = hand.cycle(time.monotonic())
    assert state.names == list(JOINT_NAMES)
    assert state.position[0] == pytest.approx(0.5, abs=0.01)
    assert state.position[1] == pytest.approx(motors["pair"].lower, abs=0.01)
    for name in JOINT_NAMES:
        low, high = motors[name].count_limits()
        assert all(low <= g <= high for g in emulator.servo(ID[name]).goal_history)


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_non_finite_commands_never_reach_the_bus(bus, emulator, bad):
    hand = make_hand(bus)
    before = {n: emulator.register(ID[n], ct.GOAL_POSITION) for n in JOINT_NAMES}
    ok, reason = hand.command(["twist", "pair"], [3.0, bad], time.monotonic())
    assert not ok and "non-finite" in reason and hand.rejected == 1
    for _ in range(5):
        hand.cycle(time.monotonic())
    assert {n: emulator.register(ID[n], ct.GOAL_POSITION) for n in JOINT_NAMES} == before


def test_overload_retargets_the_goal_to_the_present_position(bus, emulator):
    hand = make_hand(bus, overload_current=0.5, overload_time=0.1)
    finger = emulator.servo(ID["finger"])
    with emulator.lock:
        finger.obstacle = finger.position - 300  # the finger closes on an object
    hand.command(["finger"], [1.0], time.monotonic())
    run_until(hand, lambda: hand.joints["finger"].retargets >= 1, what="a load re-target")
    run_until(hand, lambda: abs(emulator.register(ID["finger"], ct.GOAL_POSITION)
                                - finger.obstacle) <= 2, what="the goal at the obstacle")
    run_until(hand, lambda: abs(emulator.register(ID["finger"], ct.PRESENT_CURRENT)) < 20,
              what="the current to drop")


@pytest.mark.parametrize("action", ["hold", "torque_off"])
def test_command_watchdog(bus, emulator, action):
    hand = make_hand(bus, command_timeout=0.2, timeout_action=action)
    with emulator.lock:
        emulator.servo(ID["twist"]).tau = 0.5  # slow enough to be mid-move at the timeout
    target = default_hand()[0].to_counts(1.0)
    hand.command(["twist"], [1.0], time.monotonic())
    run_until(hand, lambda: hand.timed_out, what="the command timeout")
    if action == "hold":
        def held():
            hand.cycle(time.monotonic())
            goal = emulator.register(ID["twist"], ct.GOAL_POSITION)
            present = emulator.register(ID["twist"], ct.PRESENT_POSITION)
            return goal < target - 20 and abs(present - goal) <= 2
        wait_until(held, 10, 0.01, "the twist to hold short of its commanded goal")
        assert emulator.servo(ID["twist"]).torque_on and hand.enabled
    else:
        assert not any(s.torque_on for s in emulator.servos.values()) and not hand.enabled


def test_the_watchdog_arms_with_the_first_command_after_enabling(bus, emulator):
    hand = make_hand(bus, command_timeout=0.1, timeout_action="torque_off")
    began = time.monotonic()
    run_until(hand, lambda: time.monotonic() - began > 0.4, what="0.4 s without commands")
    assert hand.enabled and not hand.timed_out  # nobody has commanded yet: it just holds
    hand.command(["twist"], [0.2], time.monotonic())
    run_until(hand, lambda: hand.timed_out, what="the command timeout")
    assert not hand.enabled and not any(s.torque_on for s in emulator.servos.values())
    hand.command(["twist"], [0.3], time.monotonic())  # a late command does not re-enable
    hand.cycle(time.monotonic())
    assert not hand.enabled and not emulator.servo(ID["twist"]).torque_on


def test_enabling_a_joint_resting_outside_its_limits_holds_it_at_the_nearest_limit(bus, emulator):
    with emulator.lock:
        emulator.servo(ID["finger"]).position = 100.0  # sagged past its open end (204 counts)
    hand = make_hand(bus)
    assert emulator.servo(ID["finger"]).torque_on
    assert emulator.register(ID["finger"], ct.GOAL_POSITION) == 204
    run_until(hand, lambda: abs(emulator.register(ID["finger"], ct.PRESENT_POSITION) - 204) <= 2,
              what="the finger at its open limit")


def test_hardware_error_is_reported_and_reboot_restores_torque(bus, emulator):
    hand = make_hand(bus)
    emulator.latch_error(ID["thumb"], ct.HW_OVERLOAD)
    hand.cycle(time.monotonic())
    fault = hand.joints["thumb"].fault
    assert fault.kind is FaultKind.HARDWARE and "overload" in fault.detail
    assert not emulator.servo(ID["thumb"]).torque_on
    report = {r.name: r for r in hand.report()}
    thumb = report["hand_driver/thumb"]
    assert thumb.level == 2 and "overload" in thumb.message
    ok, message = hand.reboot(time.monotonic())
    assert ok and "thumb" in message
    assert emulator.servo(ID["thumb"]).torque_on and hand.joints["thumb"].fault is None


def test_estop_refuses_enable_until_released(bus, emulator):
    hand = make_hand(bus)
    hand.estop(True)
    wait_until(lambda: not any(s.torque_on for s in emulator.servos.values()), 5,
               what="torque off")
    assert hand.enable(True, time.monotonic()) == (False, "e-stop is active")
    hand.estop(False)
    assert hand.enable(True, time.monotonic())[0]
    assert all(s.torque_on for s in emulator.servos.values())


def test_vanished_servo_rejoins_set_up_and_engaged(bus, emulator):
    hand = make_hand(bus)
    bus.probe_interval = 0.1
    emulator.servo(ID["pair"]).faults.vanished = True
    state = hand.cycle(time.monotonic())
    assert state.names == ["twist", "finger", "thumb"]
    assert hand.joints["pair"].fault.kind is FaultKind.MISSING
    with emulator.lock:  # comes back after a power cycle: factory defaults, torque off
        emulator.servo(ID["pair"]).factory_defaults()
        emulator.servo(ID["pair"]).faults.vanished = False
    run_until(hand, lambda: hand.joints["pair"].fault is None, what="pair back")
    pair = emulator.servo(ID["pair"])
    assert pair.torque_on and pair.get(ct.RETURN_DELAY_TIME) == 0


def test_a_servo_back_from_a_glitch_resumes_without_a_new_set_up(bus, emulator):
    hand = make_hand(bus, bus_watchdog=0.1)
    finger = emulator.servo(ID["finger"])
    with emulator.lock:
        finger.table[ct.RETURN_DELAY_TIME.address] = 7  # a marker a new set-up would reset to 0
        finger.faults.vanished = True
    began = time.monotonic()
    run_until(hand, lambda: time.monotonic() - began > 0.3, what="0.3 s without the finger")
    assert hand.joints["finger"].fault.kind is FaultKind.MISSING
    assert emulator.register(ID["finger"], ct.BUS_WATCHDOG) == -1  # its own watchdog expired
    finger.faults.vanished = False
    run_until(hand, lambda: hand.joints["finger"].fault is None, what="the finger back")
    assert finger.torque_on and finger.get(ct.RETURN_DELAY_TIME) == 7
    goal = default_hand()[2].to_counts(1.5)
    hand.command(["finger"], [1.5], time.monotonic())
    run_until(hand, lambda: emulator.register(ID["finger"], ct.GOAL_POSITION) == goal,
              what="goals accepted again (watchdog re-armed)")
