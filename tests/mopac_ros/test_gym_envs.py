"""The Gymnasium envs: API checks, episode length, rewards equal to the measured angle changes."""

from __future__ import annotations

import math
import pickle

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import mopac_ros.sim.gym_envs  # noqa: F401  (registers the env ids)
from mopac_ros.sim.hand_model.model import Randomization
from mopac_ros.tasks import HOME_POSE, ActionMap, twist_angle

ENV_IDS = ["OpenHandValve-v0", "OpenHandKnob-v0", "OpenHandGaiting-v0"]


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_check_env_passes(env_id):
    env = gym.make(env_id)
    check_env(env.unwrapped, skip_render_check=True)
    assert env.action_space == gym.spaces.Box(-1.0, 1.0, (4,), np.float32)
    env.close()


@pytest.mark.parametrize("env_id", ["OpenHandValve-v0", "OpenHandKnob-v0"])
def test_valve_episodes_truncate_at_50_and_rewards_are_valve_angle_changes(env_id):
    env = gym.make(env_id)
    _, info = env.reset(seed=3)
    angle = info["valve_angle"]
    for step in range(1, 51):
        _, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert reward == pytest.approx(info["valve_angle"] - angle, abs=1e-12)
        assert reward == info["valve_rotation"]
        angle = info["valve_angle"]
        assert not terminated
        assert truncated == (step == 50)
    env.close()


@pytest.mark.parametrize("env_id", ["OpenHandValve-v0", "OpenHandKnob-v0"])
def test_episodes_begin_as_on_the_robot_the_valve_kept_and_the_hand_home(env_id):
    env = gym.make(env_id)
    env.reset(seed=0)
    gait = scripted_gait_actions()
    # ends released with the turntable at -0.5: HOME_POSE moves all servos at once, and the
    # turntable centring faster than the fingers open drags a grasped valve (0.9 rad)
    for k in range(50):
        *_, info = env.step(gait[(k + 3) % 4])
    end = info["valve_angle"]
    _, info = env.reset()  # no seed: the env node's protocol, HOME_TIME s at HOME_POSE
    # not reset: the hand going home from open moves the valve little
    assert info["valve_angle"] == pytest.approx(end, abs=0.3)
    sim = env.unwrapped.sim
    assert np.array_equal(sim.goals(), HOME_POSE)
    assert np.allclose(sim.read().motor_position, HOME_POSE, atol=0.05)
    _, info = env.reset(seed=0)  # a seed restarts the scene: the seeded start angle again
    _, again = env.reset(seed=0)
    assert info["valve_angle"] == again["valve_angle"] != pytest.approx(end, abs=0.3)
    env.close()


def scripted_gait_actions(close: float = 1.5) -> list[np.ndarray]:
    """The open-loop twist gait of the power pair as env actions (absolute goals)."""
    amap = ActionMap()
    cycle = [(-0.5, 0.0), (-0.5, close), (0.5, close), (0.5, 0.0)]
    return [amap.normalise(np.array([t, p, 0.0, 0.0])) for t, p in cycle]


def test_scripted_gait_earns_a_positive_return_on_the_penta_valve_and_random_does_not():
    env = gym.make("OpenHandValve-v0")
    gait = scripted_gait_actions()
    returns = []
    for seed in range(2):
        env.reset(seed=seed)
        returns.append(sum(env.step(gait[k % 4])[1] for k in range(50)))
    random_returns = []
    for seed in range(2):
        env.reset(seed=seed)
        env.action_space.seed(seed)
        random_returns.append(sum(env.step(env.action_space.sample())[1] for _ in range(50)))
    assert min(returns) > 3.0
    assert min(returns) > max(random_returns) + 2.0
    env.close()


def test_gaiting_reward_is_the_object_rotation_and_a_drop_ends_the_episode():
    env = gym.make("OpenHandGaiting-v0")
    env.reset(seed=0)
    sim = env.unwrapped.sim
    amap = ActionMap()
    z = np.array([0.0, 0.0, 1.0])
    previous = sim.object_pose()[1]
    # release the precision fingers and twist the power pair: the apple turns with it
    for twist in (0.0, 0.4):
        _, reward, terminated, _, info = env.step(amap.normalise(np.array([twist, 0.6, 0, 0])))
        q = sim.object_pose()[1]
        inverse = previous * np.array([1.0, -1.0, -1.0, -1.0])
        w1, v1 = q[0], q[1:]
        w2, v2 = inverse[0], inverse[1:]
        relative = np.concatenate([[w1 * w2 - v1 @ v2], w1 * v2 + w2 * v1 + np.cross(v1, v2)])
        assert reward == pytest.approx(twist_angle(relative, z), abs=1e-9)
        assert not terminated
        previous = q
    assert reward > 0.2
    # open everything: the apple falls and the episode terminates on the drop
    steps = 0
    for steps in range(1, 51):  # noqa: B007 - the step count is asserted below
        _, _, terminated, truncated, info = env.step(-np.ones(4))
        if terminated:
            break
    assert terminated and not truncated and steps < 10
    assert info["end_reason"] == "drop: object below the grasp"
    env.close()


def test_domain_randomisation_is_off_by_default_and_varies_the_model_when_on():
    plain = gym.make("OpenHandValve-v0").unwrapped
    nominal = plain.sim.model.dof_frictionloss.copy()
    plain.reset(seed=1)
    assert np.array_equal(plain.sim.model.dof_frictionloss, nominal)
    spread = Randomization(friction=0.2, damping=0.2, valve_friction=0.3, mass=0.1,
                           sensor_noise=0.01)
    env = gym.make("OpenHandValve-v0", randomization=spread).unwrapped
    draws = []
    for seed in range(2):
        env.reset(seed=seed)
        draws.append(env.sim.model.dof_frictionloss.copy())
    valve = env.sim.model.joint("valve").dofadr[0]
    assert draws[0][valve] != draws[1][valve]
    assert all(abs(d[valve] / nominal[valve] - 1) <= 0.3 for d in draws)
    readings = [env.sim.read().motor_position for _ in range(2)]
    assert not np.array_equal(*readings)  # sensor noise
    assert math.isfinite(env.step(np.zeros(4))[1])


NOISY = {"randomization": {"friction": 0.2, "mass": 0.1, "sensor_noise": 0.01}}


def rollout(env: gym.Env, actions: np.ndarray) -> list[tuple]:
    """(observation, reward, terminated, truncated) of each action, until the episode ends."""
    steps = []
    for action in actions:
        steps.append(env.step(action)[:4])
        if steps[-1][2] or steps[-1][3]:
            break
    return steps


def assert_same(run_a: list[tuple], run_b: list[tuple]) -> None:
    assert len(run_a) == len(run_b)
    for a, b in zip(run_a, run_b, strict=True):
        assert np.array_equal(a[0], b[0]) and a[1:] == b[1:]


@pytest.mark.parametrize("env_id", ["OpenHandValve-v0", "OpenHandGaiting-v0"])
def test_a_seed_fixes_an_episode_even_with_noise_and_randomisation(env_id):
    actions = np.random.default_rng(2).uniform(-1, 1, (5, 4))
    runs = []
    for _ in range(2):
        env = gym.make(env_id, **NOISY)
        env.reset(seed=7)
        runs.append(rollout(env, actions))
    assert_same(*runs)


@pytest.mark.parametrize("env_id", ["OpenHandValve-v0", "OpenHandGaiting-v0"])
def test_checkpointed_env_state_continues_an_episode_exactly(env_id, monkeypatch):
    # the trainer's own save/restore path (mopac_core.envs), through a pickle round trip
    from mopac_core import envs as core_envs

    make = gym.make
    monkeypatch.setattr(core_envs.gym, "make", lambda env_id, **kw: make(env_id, **NOISY, **kw))
    first = core_envs.make_env(env_id)
    first.reset(seed=5)
    actions = np.random.default_rng(5).uniform(-1, 1, (50, 4))
    rollout(first, actions[:4])
    saved = pickle.loads(pickle.dumps(core_envs.env_state(first)))
    second = core_envs.make_env(env_id)
    second.reset(seed=99)
    core_envs.restore_env_state(second, saved)
    rest = rollout(first, actions[4:])
    assert_same(rest, rollout(second, actions[4:]))
    # the time limit carried over too: a full episode is truncated after 4 + 46 steps
    assert rest[-1][2] or (len(rest) == 46 and rest[-1][3])


def test_scripted_finger_gait_turns_the_apple_without_dropping_it_from_every_start():
    """Every gaiting reset runs the crane from a random rest pose of the apple, so the start
    grasps, and with them the episodes, differ; the open-loop gait holds the apple through all
    50 steps of each and turns it well past the task's 2.0 rad threshold (3.6-6.1 rad over
    seeds 0-11)."""
    env = gym.make("OpenHandGaiting-v0")
    amap, g, t = ActionMap(), 0.6, 0.5
    # hand the apple between the power pair and the precision fingers, twisting the pair
    cycle = [(t, g, g, g), (t, 0, g, g), (-t, 0, g, g), (-t, g, g, g), (-t, g, 0, 0), (t, g, 0, 0)]
    goals = [(0, g, 0, 0), (t, g, 0, 0)] + cycle * 8
    totals, starts = [], []
    for seed in range(4):
        obs, _ = env.reset(seed=seed)
        starts.append(obs)
        total = 0.0
        for k in range(50):
            _, reward, terminated, truncated, _ = env.step(amap.normalise(np.array(goals[k])))
            total += reward
            assert not terminated, f"seed {seed}: dropped at step {k}"
        assert truncated
        totals.append(total)
    assert min(totals) > 3.0, totals
    assert len({round(x, 6) for x in totals}) == len(totals)  # no two episodes alike
    assert not np.array_equal(starts[0], starts[1])
    env.close()
