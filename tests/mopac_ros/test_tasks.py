"""Task code shared by the envs and the env node: action mapping, observations, rewards, drops."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mopac_ros.tasks import (
    MOTOR_NAMES,
    SIM_MOTOR_LIMITS,
    TASKS,
    ActionMap,
    GaitingTask,
    SensorReading,
    ValveTask,
    make_task,
    twist_angle,
)


def reading(t: float = 0.0, valve: float = 0.0, yaw: float = 0.0, z: float = -0.047,
            visible: bool = True) -> SensorReading:
    q = np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])
    return SensorReading(t, np.zeros(4), np.zeros(4), np.zeros(4), valve_angle=valve,
                         object_position=np.array([0.0, 0.0, z]), object_quaternion=q,
                         object_visible=visible)


def test_absolute_actions_span_the_limits():
    amap = ActionMap()
    low = [SIM_MOTOR_LIMITS[n][0] for n in MOTOR_NAMES]
    high = [SIM_MOTOR_LIMITS[n][1] for n in MOTOR_NAMES]
    assert np.allclose(amap.goals(-np.ones(4)), low)
    assert np.allclose(amap.goals(np.ones(4)), high)
    assert np.allclose(amap.normalise(amap.goals(np.array([0.2, -0.4, 0.6, 1.0]))),
                       [0.2, -0.4, 0.6, 1.0])


def test_out_of_range_actions_are_clipped_and_counted_and_nan_is_rejected():
    amap = ActionMap()
    assert np.allclose(amap.goals(np.full(4, 3.0)), amap.high)
    assert amap.clipped == 1
    for bad in (np.array([np.nan, 0, 0, 0]), np.array([0, np.inf, 0, 0])):
        with pytest.raises(ValueError, match="not finite"):
            amap.goals(bad)
    with pytest.raises(ValueError, match="4 values"):
        amap.goals(np.zeros(3))


def test_relative_actions_move_the_previous_goal_within_limits():
    amap = ActionMap(mode="relative", max_delta=0.25)
    previous = np.array([0.0, 1.0, 2.1, 0.0])
    goals = amap.goals(np.array([1.0, -1.0, 1.0, -1.0]), previous)
    assert np.allclose(goals, [0.25, 0.75, 2.2, 0.0])


def test_twist_angle_is_the_rotation_about_the_axis_only():
    z = np.array([0.0, 0.0, 1.0])
    yaw = np.array([math.cos(0.35), 0.0, 0.0, math.sin(0.35)])
    assert twist_angle(yaw, z) == pytest.approx(0.7)
    tilt = np.array([math.cos(0.2), math.sin(0.2), 0.0, 0.0])
    assert twist_angle(tilt, z) == pytest.approx(0.0)


def test_valve_reward_is_the_angle_change_per_step():
    task = ValveTask(symmetry=5)
    obs = task.reset(reading(valve=1.0))
    assert obs.shape == (task.observation_size,)
    assert obs[12] == pytest.approx(math.sin(5.0)) and obs[13] == pytest.approx(math.cos(5.0))
    step = task.step(reading(0.2, valve=1.3))
    assert step.reward == pytest.approx(0.3) and step.terms == {"valve_rotation": step.reward}
    assert task.step(reading(0.4, valve=1.1)).reward == pytest.approx(-0.2)


def test_gaiting_reward_is_the_object_rotation_about_the_palm_axis_across_pi():
    task = GaitingTask()
    task.reset(reading(yaw=3.0))
    step = task.step(reading(0.2, yaw=-3.0))  # +0.283 rad through the +-pi seam
    assert step.reward == pytest.approx(2 * math.pi - 6.0)
    assert not step.terminated


def test_gaiting_drop_when_unseen_too_long_or_below_the_grasp():
    task = GaitingTask(drop_timeout=0.5, drop_distance=0.05)
    task.reset(reading())
    unseen = task.step(reading(0.3, visible=False))
    assert not unseen.terminated and unseen.reward == 0.0 and unseen.observation[-1] == 0.0
    assert task.step(reading(0.6, visible=False)).reason == "drop: object not seen"
    task.reset(reading(1.0))
    fallen = task.step(reading(1.2, yaw=1.0, z=-0.2))
    assert fallen.terminated and fallen.reason == "drop: object below the grasp"
    assert fallen.reward == 0.0  # the tumble of a falling object earns nothing


def test_non_finite_sensor_readings_raise():
    bad = reading()
    bad.motor_velocity[2] = np.nan
    with pytest.raises(ValueError, match="motor_velocity"):
        ValveTask().reset(bad)


def test_make_task_builds_every_task_and_rejects_unknown_names():
    sizes = {name: make_task(name).observation_size for name in TASKS}
    assert sizes == {"valve": 15, "knob": 15, "gaiting": 21}
    assert make_task("knob").symmetry == 1 and make_task("valve").symmetry == 5
    limits = {"twist": (2.0, 4.2), "pair": (2.5, 5.6), "finger": (0.3, 3.1), "thumb": (0.3, 3.1)}
    assert np.allclose(make_task("valve", ActionMap(limits)).action_map.goals(-np.ones(4)),
                       [2.0, 2.5, 0.3, 0.3])
    with pytest.raises(ValueError, match="unknown task"):
        make_task("juggling")


def test_saved_task_state_continues_an_episode_identically():
    task = GaitingTask()
    task.reset(reading(yaw=0.1))
    task.step(reading(0.2, yaw=0.4))
    saved = task.state()
    expected = task.step(reading(0.4, yaw=0.9, visible=False))
    fresh = GaitingTask()
    fresh.reset(reading(yaw=-2.0, z=-0.3))
    fresh.set_state(saved)
    got = fresh.step(reading(0.4, yaw=0.9, visible=False))
    assert np.array_equal(got.observation, expected.observation)
    assert (got.reward, got.terminated) == (expected.reward, expected.terminated)
    valve = ValveTask()
    valve.reset(reading(valve=2.0))
    other = ValveTask()
    other.set_state(valve.state())
    assert other.step(reading(0.2, valve=2.5)).reward == pytest.approx(0.5)


def test_gaiting_episode_that_starts_unseen_starts_from_the_nominal_pose():
    task = GaitingTask()
    task.reset(reading(yaw=1.0, z=-0.3))  # an episode that ended in a drop
    obs = task.reset(reading(2.0, z=-0.3, visible=False))
    assert np.allclose(obs[12:15], 0.0)  # no offset from the grasp
    step = task.step(reading(2.2, visible=False))
    assert not step.terminated  # not a drop until unseen for drop_timeout
