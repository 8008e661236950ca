"""Physics sanity of the Model Q scenes: fingers, differential, geared valve, crane, gaits."""

from __future__ import annotations

import numpy as np
import pytest

from mopac_ros.sim.hand_sim import HandSim, SimCrane
from mopac_ros.tasks import SIM_MOTOR_LIMITS, GaitingTask
from reset_crane.sequence import Phase


def hand_in_free_air() -> HandSim:
    """The valve scene with the valve moved out of the fingers' reach."""
    sim = HandSim("valve", seed=0)
    sim.model.body("valve").pos = (0.5, 0.5, 0.1)
    sim.step(0.5)  # settle under gravity
    return sim


def flexion(sim: HandSim, finger: str) -> float:
    """Sum of a finger's two joint angles (rad)."""
    return float(sim.data.joint(f"{finger}_j1").qpos[0] + sim.data.joint(f"{finger}_j2").qpos[0])


def test_closing_one_finger_flexes_only_that_finger():
    sim = hand_in_free_air()
    before = {f: flexion(sim, f) for f in ("finger", "thumb", "pair_a", "pair_b")}
    sim.set_goals({"finger": 1.0})
    sim.step(1.0)
    assert flexion(sim, "finger") - before["finger"] > 1.0
    for other in ("thumb", "pair_a", "pair_b"):
        assert abs(flexion(sim, other) - before[other]) < 0.05
    assert sim.read().motor_position[2] == pytest.approx(1.0, abs=0.05)


def test_differential_keeps_closing_the_free_finger_when_its_partner_is_blocked():
    free = hand_in_free_air()
    free.set_goals({"pair": 0.8})
    free.step(1.0)
    blocked = hand_in_free_air()
    for joint in ("pair_a_j1", "pair_a_j2"):  # an obstacle holds finger a where it rests
        blocked.model.joint(joint).range[1] = blocked.model.joint(joint).range[0] + 0.05
    blocked.set_goals({"pair": 0.8})
    blocked.step(1.0)
    assert flexion(blocked, "pair_a") < 0.0
    # with its partner stuck, finger b takes up the whole tendon travel: about twice the flexion
    assert flexion(blocked, "pair_b") > 1.6 * flexion(free, "pair_b")
    assert blocked.read().motor_position[1] == pytest.approx(0.8, abs=0.05)


def _turn_under_twice_the_breakaway(sim: HandSim) -> float:
    """How far (rad) the valve turns in 1 s under twice its breakaway torque."""
    dof = sim.model.joint("valve").dofadr[0]
    start = sim.read().valve_angle
    sim.data.qfrc_applied[dof] = 2.0 * sim.model.dof_frictionloss[dof]
    sim.step(1.0)
    sim.data.qfrc_applied[dof] = 0.0
    return sim.read().valve_angle - start


@pytest.mark.parametrize("scene", ["valve", "knob"])
def test_valve_does_not_creep_under_its_breakaway_torque(scene):
    sim = HandSim(scene, seed=0)
    dof = sim.model.joint("valve").dofadr[0]
    breakaway = sim.model.dof_frictionloss[dof]
    start = sim.read().valve_angle
    sim.data.qfrc_applied[dof] = 0.8 * breakaway
    sim.step(2.0)
    assert abs(sim.read().valve_angle - start) < 2e-3  # < 0.06 deg/s
    assert _turn_under_twice_the_breakaway(sim) > 0.1


@pytest.mark.parametrize("close", [1.4, 2.0, 2.2])
@pytest.mark.parametrize("scene", ["valve", "knob"])
def test_an_opened_hand_leaves_the_valve_free_after_any_grasp(scene, close):
    """No finger trap: fingers closed on the valve (or knob) and opened again must not stay
    resting on it. At 12 angles across a spoke period, turntable at 0 and 0.6 rad: close all
    fingers to `close`, open them, and the valve turns under twice its breakaway torque as far
    as the untouched valve does. (On the scenes before the fix, 15 mm lower, closed to 2.0 or
    2.2: the valve's median turned 0.3 rad of the free 0.51, some 0.02; the knob 0.13.)"""
    free = _turn_under_twice_the_breakaway(HandSim(scene, seed=0))
    for twist in (0.0, 0.6):
        for angle in np.linspace(0.0, 2 * np.pi / 5, 12, endpoint=False):
            sim = HandSim(scene, seed=0)
            sim.data.qpos[sim.model.joint("valve").qposadr[0]] = angle
            sim.set_goals([twist, close, close, close])
            sim.step(2.0)
            sim.set_goals([twist, 0.0, 0.0, 0.0])
            sim.step(2.0)
            turned = _turn_under_twice_the_breakaway(sim)
            assert turned == pytest.approx(free, rel=0.05), (twist, angle, turned, free)


def twist_gait(sim: HandSim, close: float, cycles: int, dt: float = 0.2) -> float:
    """Open-loop grasp-twist-release-return gait with the power pair; the valve's rotation."""
    start = sim.read().valve_angle
    for _ in range(cycles):
        for twist, pair in ((-0.5, 0.0), (-0.5, close), (0.5, close), (0.5, 0.0)):
            sim.set_goals([twist, pair, 0.0, 0.0])
            sim.step(dt)
    return sim.read().valve_angle - start


def test_knob_turns_under_a_grasp_and_twist_motion():
    sim = HandSim("knob", seed=0)
    assert twist_gait(sim, close=2.0, cycles=3) > 0.6


def test_twisting_the_open_hand_leaves_the_knob_alone():
    sim = HandSim("knob", seed=0)
    assert abs(twist_gait(sim, close=0.0, cycles=3)) < 0.02


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_scripted_gait_turns_the_penta_valve_forward(seed):
    sim = HandSim("valve", seed=seed)
    assert twist_gait(sim, close=1.5, cycles=12) > 1.5


def test_apple_is_held_in_the_start_grasp_the_gaiting_task_expects():
    sim = HandSim("gaiting")
    start, _ = sim.object_pose()
    sim.step(3.0)
    position, _ = sim.object_pose()
    assert np.linalg.norm(position - start) < 3e-3
    assert np.linalg.norm(position - GaitingTask().nominal_position) < 3e-3


def test_crane_lifts_a_dropped_apple_back_into_the_grasp():
    sim = HandSim("gaiting")
    start, _ = sim.object_pose()
    sim.set_goals(np.zeros(4))
    sim.step(2.0)
    assert sim.object_pose()[0][2] < -0.3  # on the floor, tether slack
    crane = SimCrane(sim)
    assert crane.start()[0]
    states = []
    while crane.running:
        crane.advance(0.1)
        states.append(crane.phase.value)
        assert len(states) < 300, "crane sequence did not end in 30 s"
    assert crane.phase is Phase.IDLE and crane.result[0], crane.result
    assert states.index("lifting") < states.index("holding") < states.index("lowering") \
        < states.index("releasing")
    sim.step(2.0)
    assert np.linalg.norm(sim.object_pose()[0] - start) < 0.01


def test_aborted_crane_reset_ends_in_fault_with_the_winch_slack():
    sim = HandSim("gaiting")
    sim.set_goals(np.zeros(4))
    sim.step(2.0)
    crane = SimCrane(sim)
    crane.start()
    crane.advance(3.0)
    assert crane.phase is Phase.LIFTING
    lifted = sim.object_pose()[0][2]
    assert lifted > -0.4  # on its way up
    crane.abort("e-stop")
    crane.advance(2.0)
    assert crane.phase is Phase.FAULT and not crane.running
    assert sim.object_pose()[0][2] < lifted - 0.05  # the rope no longer holds it
    assert crane.start()[0]  # a new reset recovers
    while crane.running:
        crane.advance(0.5)
    assert crane.phase is Phase.IDLE and crane.result[0], crane.result


@pytest.mark.parametrize("motor", range(4))
def test_servos_run_no_faster_than_the_xm430_and_draw_little_current_at_full_speed(motor):
    """Full-range goal step in free air: the XM430 at 12 V runs 46 rpm (4.82 rad/s) unloaded;
    at full drive (the actuator at its 4.1 N·m stall torque) its current, the motor torque, falls
    towards 0 at that speed."""
    sim = hand_in_free_air()
    name = list(SIM_MOTOR_LIMITS)[motor]
    low, high = SIM_MOTOR_LIMITS[name]
    goals = np.zeros(4)
    goals[motor] = low
    sim.set_goals(goals)
    sim.step(1.0)
    goals[motor] = high
    sim.set_goals(goals)
    start, peak, effort_at_peak, drive = sim.time, 0.0, None, None
    while sim.time - start < 0.6:
        sim.step(sim.timestep)
        reading = sim.read()
        if reading.motor_velocity[motor] > peak:
            peak, effort_at_peak = reading.motor_velocity[motor], reading.motor_effort[motor]
            drive = sim.data.actuator_force[sim.model.actuator(name).id]
    assert 4.3 < peak <= 4.85
    assert drive == pytest.approx(4.1) and abs(effort_at_peak) < 0.5


def test_torque_off_servos_exert_nothing_and_ignore_goals():
    sim = hand_in_free_air()
    sim.set_goals([0.3, 1.0, 1.0, 1.0])
    sim.step(1.0)
    closed = sim.read().motor_position
    sim.enable(False)
    sim.set_goals(np.zeros(4))
    sim.step(0.5)
    reading = sim.read()
    assert np.all(reading.motor_effort == 0.0)
    # back-driven only by the finger springs through the spool damping: far from the goal 0
    assert np.all(reading.motor_position[1:] > 0.5 * closed[1:])
    sim.enable(True)  # holds where it is
    assert np.allclose(sim.goals(), reading.motor_position)


def test_goals_are_clipped_to_limits_and_bad_goals_are_rejected():
    sim = HandSim("valve", seed=0)
    clipped = sim.set_goals([5.0, -1.0, 1.0, 1.0])
    assert clipped[0] == SIM_MOTOR_LIMITS["twist"][1] and clipped[1] == SIM_MOTOR_LIMITS["pair"][0]
    assert sim.clipped_goals == 1
    for names, positions in ((["finger"], [np.nan]), (["wrist"], [0.1]),
                             (["finger", "thumb"], [0.2])):
        with pytest.raises(ValueError):
            sim.command(names, positions)
    assert np.array_equal(sim.goals(), clipped)  # nothing of a rejected command got through
    assert np.array_equal(sim.command(["thumb"], [0.5]), [*clipped[:3], 0.5])
