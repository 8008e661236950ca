"""The hardware twin's physics/register coupling (ROS-free): the drivers' own ROS-free classes
(HandController, ValveEncoder, DynamixelWinch) over real dynamixel-sdk on the twin's ptys,
the physics stepped by the test on a clock it moves itself."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mopac_ros.sim.twin import Twin
from mopac_ros.tasks import MOTOR_NAMES, GaitingTask
from openhand_driver import control_table as ct
from openhand_driver.bus import DynamixelBus
from openhand_driver.hand_controller import HandConfig, HandController
from openhand_driver.motors import default_hand
from openhand_driver.valve import DEFAULT_VALVE, ValveEncoder
from reset_crane.sequence import Phase, ResetSequence
from reset_crane.winch import DynamixelWinch
from tests.openhand_driver.emulation import LATENCY_MS


class Clock:
    """The twin's clock, moved by the test (s)."""

    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def run(twin: Twin, clock: Clock, duration: float, each: callable = lambda: None,
        dt: float = 0.01) -> None:
    """Advance the clock and the physics by `duration` s in steps of `dt`, calling `each`."""
    for _ in range(round(duration / dt)):
        clock.now += dt
        twin.advance(clock.now)
        each()


@pytest.fixture
def valve_twin():
    clock = Clock()
    twin = Twin("valve", seed=0, clock=clock).start()
    buses = {name: DynamixelBus(bus.path, latency_ms=LATENCY_MS) for name, bus in
             twin.buses.items()}
    for bus in buses.values():
        bus.open()
    yield twin, clock, buses
    for bus in buses.values():
        bus.close()
    twin.close()


def test_hand_goals_move_the_joints_through_the_driver_calibration(valve_twin):
    twin, clock, buses = valve_twin
    config = HandConfig(bus_watchdog=0.0, overload_time=100.0, command_timeout=100.0)
    hand = HandController(buses["hand"], default_hand(), config)
    assert hand.setup() == []
    # the servos report the scene's start pose through the driver's calibration
    state = hand.cycle(clock.now)
    np.testing.assert_allclose(state.position, twin.sim.read().motor_position, atol=2e-3)
    assert hand.enable(True, clock.now)[0]
    goals = [0.3, 1.0, 0.8, 0.5]
    assert hand.command(["twist", "pair", "finger", "thumb"], goals, clock.now)[0]
    run(twin, clock, 1.5, lambda: hand.cycle(clock.now))
    position = twin.sim.read().motor_position
    np.testing.assert_allclose(twin.sim.goals(), goals, atol=2e-3)  # the actuators' targets
    np.testing.assert_allclose(position, goals, atol=0.15)  # 0.92 A: springs hold some back
    state = hand.cycle(clock.now)
    np.testing.assert_allclose(state.position, position, atol=2e-3)
    # the efforts are the actuator forces in the driver's sign convention
    forces = twin.sim.data.actuator_force[[twin.sim.model.actuator(n).id for n in state.names]]
    np.testing.assert_allclose(state.effort, forces, atol=0.01)


def test_torque_off_frees_the_joints_and_the_current_limit_bounds_the_force(valve_twin):
    twin, clock, buses = valve_twin
    hand = HandController(buses["hand"], default_hand(), HandConfig(bus_watchdog=0.0,
                                                                    current_limit=0.5))
    hand.setup()
    hand.enable(True, clock.now)
    hand.command(["pair"], [2.0], clock.now)
    run(twin, clock, 0.8, lambda: hand.cycle(clock.now))  # the pair closes onto the valve, stalls
    pair = twin.sim.model.actuator("pair").id
    limit = 0.5 * 4.1 / 2.3  # N·m: 0.5 A through the torque constant
    i = MOTOR_NAMES.index("pair")
    assert abs(twin.sim.read().motor_velocity[i]) < 0.2
    assert twin.sim.read().motor_position[i] < 1.5  # short of its goal: blocked
    assert twin.sim.motor_torque()[i] == pytest.approx(limit, rel=0.05)
    hand.enable(False, clock.now)
    run(twin, clock, 0.5, lambda: hand.cycle(clock.now))
    assert twin.sim.data.actuator_force[pair] == 0.0
    assert not any(twin.torque_states().values())
    state = hand.cycle(clock.now)
    assert max(abs(e) for e in state.effort) == 0.0


def test_a_sustained_overload_latches_the_hardware_error_and_torque_goes_off(valve_twin):
    twin, clock, buses = valve_twin
    hand = HandController(buses["hand"], default_hand(), HandConfig(bus_watchdog=0.0))
    hand.setup()
    hand.enable(True, clock.now)
    finger = next(m for m in default_hand() if m.name == "finger")
    twin.inject({"servo": finger.servo_id, "load": -3.0})  # opens the finger beyond the limit
    run(twin, clock, 0.5, lambda: hand.cycle(clock.now))
    assert hand.joints["finger"].retargets >= 1  # the driver's load protection acted first
    run(twin, clock, 2.5, lambda: hand.cycle(clock.now))
    assert twin.torque_states()[finger.servo_id] is False
    fault = hand.joints["finger"].fault
    assert fault is not None and "overload" in str(fault)
    twin.inject({"clear": True})
    assert hand.reboot(clock.now)[0]
    assert twin.torque_states()[finger.servo_id] is True and hand.joints["finger"].fault is None


def test_the_bus_watchdog_stops_the_servos_when_the_driver_goes_quiet(valve_twin):
    twin, clock, buses = valve_twin
    hand = HandController(buses["hand"], default_hand(), HandConfig(bus_watchdog=0.1))
    hand.setup()
    hand.enable(True, clock.now)
    hand.command(["pair"], [2.0], clock.now)
    hand.cycle(clock.now)
    run(twin, clock, 0.3)  # no bus traffic: the watchdog fires and holds the present position
    _, servo = twin.servo(12)
    assert servo.get(ct.BUS_WATCHDOG) == -1
    held = twin.sim.goals()[1]
    run(twin, clock, 1.0)
    assert held < 2.0 and twin.sim.goals()[1] == pytest.approx(held)


def test_the_valve_encoder_reads_the_scenes_valve_over_several_turns(valve_twin):
    twin, clock, buses = valve_twin
    valve = ValveEncoder(buses["valve"], DEFAULT_VALVE)
    assert valve.setup() is None
    d = twin.sim.data
    dof = twin.sim.model.joint("valve").dofadr[0]
    start = valve.read(clock.now).angle
    assert start == pytest.approx(twin.sim.read().valve_angle, abs=2e-3)
    d.qfrc_applied[dof] = 0.0

    def turn() -> None:  # the valve spun from outside at ~6 rad/s; the encoder reads at 100 Hz
        d.qvel[dof] = 6.0
        valve.read(clock.now)

    run(twin, clock, 2.0, turn)
    angle = twin.sim.read().valve_angle
    assert angle - start > 2 * math.pi  # more than a turn: the encoder unwraps
    assert valve.read(clock.now).angle == pytest.approx(angle, abs=5e-3)


def test_the_cranes_reset_through_the_winch_brings_a_dropped_apple_back_to_the_palm():
    """The crane node's own ResetSequence with its default lengths over the twin's winch."""
    clock = Clock()
    twin = Twin("gaiting", seed=0, clock=clock).start()
    buses = {n: DynamixelBus(twin.buses[n].path, latency_ms=LATENCY_MS) for n in ("hand", "crane")}
    for bus in buses.values():
        bus.open()
    try:
        hand = HandController(buses["hand"], default_hand(), HandConfig())
        hand.setup()
        hand.enable(True, clock.now)
        winch = DynamixelWinch(buses["crane"])
        assert winch.setup() is None and twin.torque_states()[20]
        nominal = GaitingTask().nominal_position[2]
        assert twin.sim.object_pose()[0][2] == pytest.approx(nominal, abs=0.005)
        twin.inject({"drop_object": True})  # out of the grasp, onto the tether
        hand.command(list(MOTOR_NAMES), [0.0] * 4, clock.now)  # the env's home pose: open
        run(twin, clock, 1.5, lambda: hand.cycle(clock.now))
        assert twin.sim.object_pose()[0][2] < nominal - 0.15
        sequence = ResetSequence(winch)
        assert sequence.start(clock.now)[0]
        heights: dict[Phase, list[float]] = {}

        def step() -> None:
            hand.cycle(clock.now)
            phase = sequence.step(clock.now)
            heights.setdefault(phase, []).append(twin.sim.object_pose()[0][2])

        while sequence.running and clock.now < 60.0:
            run(twin, clock, 0.02, step)
        assert sequence.result[0], sequence.result
        assert [t.target for t in sequence.transitions] == [
            Phase.LIFTING, Phase.HOLDING, Phase.LOWERING, Phase.RELEASING, Phase.IDLE]
        assert max(heights[Phase.HOLDING]) == pytest.approx(nominal, abs=0.015)  # at the palm
    finally:
        for bus in buses.values():
            bus.close()
        twin.close()


def test_the_winch_holds_a_hanging_apple_with_torque_off():
    clock = Clock()
    twin = Twin("gaiting", seed=0, clock=clock).start()
    try:
        twin.inject({"drop_object": True})
        run(twin, clock, 2.0)  # never switched on: torque off from power-up
        assert twin.sim.object_pose()[0][2] < -0.15  # hanging on the tether
        _, winch = twin.servo(20)
        sag = (2048 - winch.position) * 2 * math.pi / 4096 * 0.015  # m of tether unwound
        assert not winch.torque_on and winch.current == 0 and abs(sag) < 0.006
    finally:
        twin.close()



def test_faults_are_injected_by_name_and_unknown_ones_refused(valve_twin):
    twin, _, buses = valve_twin
    assert buses["valve"].ping(1) is None
    twin.inject({"servo": 1, "vanished": True})
    assert buses["valve"].ping(1, retry=False) is not None
    twin.inject({"servo": 12, "hardware_error": ct.HW_OVERHEATING})
    _, pair = twin.servo(12)
    assert pair.hardware_error == ct.HW_OVERHEATING
    twin.inject({"clear": True})
    assert buses["valve"].ping(1) is None
    for bad in ({"servo": 1, "vanish": True}, {"servo": 99, "load": 1.0},
                {"drop_object": True}, {"load": 1.0}):
        with pytest.raises(ValueError):
            twin.inject(bad)
