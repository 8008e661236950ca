"""`HandController` over both of its buses: the emulated Dynamixel bus (the real bus layer over a
pty) and the MuJoCo hand's `SimBus`, so safety behaves alike in sim and on the hand: goals,
limits, load protection, watchdog, e-stop; and faults, which only the emulated servos have."""

from __future__ import annotations

import math
import time

import pytest

from mopac_ros.sim.hand_sim import SERVO_JOINTS, HandSim
from mopac_ros.sim.sim_bus import SIM_MOTORS, SimBus
from openhand_driver import control_table as ct
from openhand_driver.faults import FaultKind
from openhand_driver.hand_controller import HandConfig, HandController
from openhand_driver.motors import AMP_PER_CURRENT_UNIT, JOINT_NAMES, Motor, default_hand
from tests.ros_helpers import wait_until

ID = {m.name: m.servo_id for m in default_hand()}


class Emulated:
    """The emulated XM430s, moving in real time in the emulator's thread."""

    motors = default_hand()
    interval = 0.01  # s of real time between polls
    tolerance = 2  # counts between a settled servo and its goal

    def __init__(self, bus, emulator) -> None:
        self.bus, self.emulator = bus, emulator

    def now(self) -> float:
        return time.monotonic()

    def advance(self) -> None:
        pass

    def goal(self, name: str) -> int:
        return self.emulator.register(ID[name], ct.GOAL_POSITION)

    def present(self, name: str) -> int:
        return self.emulator.register(ID[name], ct.PRESENT_POSITION)

    def torque_on(self, name: str) -> bool:
        return self.emulator.servo(ID[name]).torque_on

    def goals_sent(self, name: str) -> list[int]:
        return self.emulator.servo(ID[name]).goal_history

    def rest_at(self, name: str, counts: int) -> None:
        with self.emulator.lock:
            self.emulator.servo(ID[name]).position = float(counts)

    def obstruct(self, name: str) -> None:
        """An object 300 counts along the closing direction."""
        servo = self.emulator.servo(ID[name])
        with self.emulator.lock:
            servo.obstacle = servo.position - 300

    def slow_down(self, name: str) -> None:
        with self.emulator.lock:
            self.emulator.servo(ID[name]).tau = 0.5


class Simulated:
    """The MuJoCo hand (valve scene, the valve out of reach), 10 ms of sim time per poll."""

    motors = SIM_MOTORS
    interval = 0.0
    tolerance = 20  # counts: a P-controlled actuator settles short of its goal under load

    def __init__(self) -> None:
        self.sim = HandSim("valve", seed=0)
        self.sim.model.body("valve").pos = (0.5, 0.5, 0.1)
        self.bus = SimBus(self.sim)
        self.sent: dict[str, list[int]] = {n: [] for n in JOINT_NAMES}

    def now(self) -> float:
        return self.sim.time

    def advance(self) -> None:
        self.sim.step(0.01)
        for name in JOINT_NAMES:
            self.sent[name].append(self.goal(name))

    def goal(self, name: str) -> int:
        return self.bus.goal[ID[name]]

    def present(self, name: str) -> int:
        return self.bus.read_states([ID[name]])[ID[name]].position

    def torque_on(self, name: str) -> bool:
        return self.bus.torque[ID[name]] and self.sim.enabled

    def goals_sent(self, name: str) -> list[int]:
        return self.sent[name]

    def rest_at(self, name: str, counts: int) -> None:
        motor = self.motors[JOINT_NAMES.index(name)]
        self.sim.data.joint(SERVO_JOINTS[name]).qpos[0] = motor.to_rad(counts)

    def obstruct(self, name: str) -> None:
        """The finger's joints stopped a little past where they are."""
        for joint in (f"{name}_j1", f"{name}_j2"):
            limits = self.sim.model.joint(joint).range
            limits[1] = self.sim.data.joint(joint).qpos[0] + 0.05

    def slow_down(self, name: str) -> None:
        self.sim.model.joint(SERVO_JOINTS[name]).damping *= 20


@pytest.fixture(params=["emulated", "sim"])
def servos(request) -> Emulated | Simulated:
    if request.param == "sim":
        return Simulated()
    return Emulated(request.getfixturevalue("bus"), request.getfixturevalue("emulator"))


@pytest.fixture
def emulated(bus, emulator) -> Emulated:
    return Emulated(bus, emulator)


def make_hand(servos, **config) -> HandController:
    hand = HandController(servos.bus, servos.motors, HandConfig(**config), log=lambda _: None)
    assert hand.setup() == []
    assert hand.enable(True, servos.now())[0]
    return hand


def run_until(hand, servos, cond, timeout=10.0, what="condition"):
    def step():
        servos.advance()
        hand.cycle(servos.now())
        return cond()
    return wait_until(step, timeout, servos.interval, what)


def motor(servos, name: str) -> Motor:
    return servos.motors[JOINT_NAMES.index(name)]


def test_commands_move_the_motors_to_clipped_goals(servos):
    hand = make_hand(servos)
    motors = {m.name: m for m in servos.motors}
    goals = [9.0, -0.5, 1.0, 1.5]  # twist above its upper limit, pair below its lower limit
    ok, note = hand.command(list(JOINT_NAMES), goals, servos.now())
    assert ok and "twist" in note and "pair" in note
    expected = {n: motors[n].to_counts(min(max(g, motors[n].lower), motors[n].upper))
                for n, g in zip(JOINT_NAMES, goals, strict=True)}
    run_until(hand, servos, lambda: all(abs(servos.present(n) - c) <= servos.tolerance
                                        for n, c in expected.items()),
              what="all joints at their goals")
    state = hand.cycle(servos.now())
    assert state.names == list(JOINT_NAMES)
    assert state.position[0] == pytest.approx(motors["twist"].upper, abs=0.01)
    assert state.position[1] == pytest.approx(motors["pair"].lower, abs=0.01)
    for name in JOINT_NAMES:
        low, high = motors[name].count_limits()
        assert all(low <= g <= high for g in servos.goals_sent(name))


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_non_finite_commands_never_reach_the_bus(servos, bad):
    hand = make_hand(servos)
    before = {n: servos.goal(n) for n in JOINT_NAMES}
    ok, reason = hand.command(["twist", "pair"], [3.0, bad], servos.now())
    assert not ok and "non-finite" in reason and hand.rejected == 1
    for _ in range(5):
        servos.advance()
        hand.cycle(servos.now())
    assert {n: servos.goal(n) for n in JOINT_NAMES} == before


def test_overload_retargets_the_goal_to_the_present_position(servos):
    hand = make_hand(servos, overload_current=0.5, overload_time=0.1)
    servos.obstruct("finger")  # the finger closes on an object
    hand.command(["finger"], [1.0], servos.now())
    run_until(hand, servos, lambda: hand.joints["finger"].retargets >= 1,
              what="a load re-target")
    run_until(hand, servos, lambda: abs(servos.goal("finger") - servos.present("finger"))
              <= servos.tolerance, what="the goal at the obstacle")
    # no longer pushing: the current falls well below the threshold (a P-controlled sim servo
    # keeps a little against the finger's springs), stays below it, nothing is re-targeted again
    overload = 0.5 / AMP_PER_CURRENT_UNIT
    run_until(hand, servos, lambda: abs(hand.joints["finger"].reading.current) < 0.3 * overload,
              what="the current to drop")
    retargets = hand.joints["finger"].retargets
    for _ in range(100):
        servos.advance()
        hand.cycle(servos.now())
        assert abs(hand.joints["finger"].reading.current) < 0.5 * overload
    assert hand.joints["finger"].retargets == retargets


@pytest.mark.parametrize("action", ["hold", "torque_off"])
def test_command_watchdog(servos, action):
    hand = make_hand(servos, command_timeout=0.2, timeout_action=action)
    servos.slow_down("twist")  # slow enough to be mid-move at the timeout
    twist = motor(servos, "twist")
    target = twist.to_counts(min(1.0, twist.upper))
    hand.command(["twist"], [1.0], servos.now())
    run_until(hand, servos, lambda: hand.timed_out, what="the command timeout")
    if action == "hold":
        def held():
            servos.advance()
            hand.cycle(servos.now())
            goal, present = servos.goal("twist"), servos.present("twist")
            return goal < target - 20 and abs(present - goal) <= servos.tolerance
        wait_until(held, 10, servos.interval, "the twist to hold short of its commanded goal")
        assert servos.torque_on("twist") and hand.enabled
    else:
        assert not any(servos.torque_on(n) for n in JOINT_NAMES) and not hand.enabled


def test_the_watchdog_arms_with_the_first_command_after_enabling(servos):
    hand = make_hand(servos, command_timeout=0.1, timeout_action="torque_off")
    began = servos.now()
    run_until(hand, servos, lambda: servos.now() - began > 0.4, what="0.4 s without commands")
    assert hand.enabled and not hand.timed_out  # nobody has commanded yet: it just holds
    hand.command(["twist"], [0.2], servos.now())
    run_until(hand, servos, lambda: hand.timed_out, what="the command timeout")
    assert not hand.enabled and not any(servos.torque_on(n) for n in JOINT_NAMES)
    hand.command(["twist"], [0.3], servos.now())  # a late command does not re-enable
    hand.cycle(servos.now())
    assert not hand.enabled and not servos.torque_on("twist")


def test_enabling_a_joint_resting_outside_its_limits_holds_it_at_the_nearest_limit(servos):
    open_end = motor(servos, "finger").count_limits()[0]
    servos.rest_at("finger", open_end - 104)  # sagged past its open end
    hand = make_hand(servos)
    assert servos.torque_on("finger")
    assert servos.goal("finger") == open_end
    run_until(hand, servos, lambda: abs(servos.present("finger") - open_end) <= servos.tolerance,
              what="the finger at its open limit")


def test_estop_refuses_enable_until_released(servos):
    hand = make_hand(servos)
    hand.estop(True)
    wait_until(lambda: not any(servos.torque_on(n) for n in JOINT_NAMES), 5, what="torque off")
    assert hand.enable(True, servos.now()) == (False, "e-stop is active")
    hand.estop(False)
    assert hand.enable(True, servos.now())[0]
    assert all(servos.torque_on(n) for n in JOINT_NAMES)


def test_hardware_error_is_reported_and_reboot_restores_torque(emulated, emulator):
    hand = make_hand(emulated)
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


def test_vanished_servo_rejoins_set_up_and_engaged(emulated, bus, emulator):
    hand = make_hand(emulated)
    bus.probe_interval = 0.1
    emulator.servo(ID["pair"]).faults.vanished = True
    state = hand.cycle(time.monotonic())
    assert state.names == ["twist", "finger", "thumb"]
    assert hand.joints["pair"].fault.kind is FaultKind.MISSING
    with emulator.lock:  # comes back after a power cycle: factory defaults, torque off
        emulator.servo(ID["pair"]).factory_defaults()
        emulator.servo(ID["pair"]).faults.vanished = False
    run_until(hand, emulated, lambda: hand.joints["pair"].fault is None, what="pair back")
    pair = emulator.servo(ID["pair"])
    assert pair.torque_on and pair.get(ct.RETURN_DELAY_TIME) == 0


def test_a_servo_back_from_a_glitch_resumes_without_a_new_set_up(emulated, emulator):
    hand = make_hand(emulated, bus_watchdog=0.1)
    finger = emulator.servo(ID["finger"])
    with emulator.lock:
        finger.table[ct.RETURN_DELAY_TIME.address] = 7  # a marker a new set-up would reset to 0
        finger.faults.vanished = True
    began = time.monotonic()
    run_until(hand, emulated, lambda: time.monotonic() - began > 0.3,
              what="0.3 s without the finger")
    assert hand.joints["finger"].fault.kind is FaultKind.MISSING
    assert emulator.register(ID["finger"], ct.BUS_WATCHDOG) == -1  # its own watchdog expired
    finger.faults.vanished = False
    run_until(hand, emulated, lambda: hand.joints["finger"].fault is None,
              what="the finger back")
    assert finger.torque_on and finger.get(ct.RETURN_DELAY_TIME) == 7
    goal = default_hand()[2].to_counts(1.5)
    hand.command(["finger"], [1.5], time.monotonic())
    run_until(hand, emulated, lambda: emulator.register(ID["finger"], ct.GOAL_POSITION) == goal,
              what="goals accepted again (watchdog re-armed)")
