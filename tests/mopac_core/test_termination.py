"""The known termination functions agree with the real environments' `terminated` flags."""

import gymnasium as gym
import numpy as np
import pytest
import torch

from mopac_core.termination import termination_fn


@pytest.mark.parametrize("env_id", ["Hopper-v5", "Walker2d-v5", "Ant-v5", "InvertedPendulum-v5",
                                    "InvertedDoublePendulum-v5"])
def test_termination_matches_the_environment(env_id):
    env = gym.make(env_id)
    fn = termination_fn(env_id)
    rng = np.random.default_rng(0)
    obs_list, flags = [], []
    env.reset(seed=0)
    while len(flags) < 3000 or sum(flags) < 5:
        obs, _, terminated, truncated, _ = env.step(rng.uniform(-1, 1, env.action_space.shape))
        obs_list.append(obs)
        flags.append(terminated)
        if terminated or truncated:
            env.reset()
    predicted = fn(torch.tensor(np.array(obs_list), dtype=torch.float32)).numpy()
    assert sum(flags) >= 5
    np.testing.assert_array_equal(predicted, np.array(flags))


def test_tasks_without_termination_never_terminate():
    fn = termination_fn("HalfCheetah-v5")
    assert not fn(torch.randn(100, 17) * 1e3).any()


def test_gaiting_model_rollouts_end_where_the_object_drops():
    """The gaiting task's drop rule read from observations: every real drop step is flagged,
    the flagged run that ends in it is no longer than drop_timeout (the unseen steps before a
    timeout drop), and ending real episodes at their first flagged step loses almost no reward
    (only an object that reappears earns after it)."""
    from mopac_core.envs import make_env
    from mopac_ros.sim.gym_envs import CONTROL_DT

    fn = termination_fn("OpenHandGaiting-v0")
    env = make_env("OpenHandGaiting-v0")
    timeout_steps = int(np.ceil(env.unwrapped.task.drop_timeout / CONTROL_DT))
    rng = np.random.default_rng(0)
    drops = below = 0
    earned = lost = 0.0
    for episode in range(45):  # 45 random episodes: ~20 drops, 3 of them below the grasp
        env.reset(seed=episode)
        observations, rewards, reason = [], [], ""
        for _ in range(50):
            obs, reward, terminated, _, info = env.step(rng.uniform(-1, 1, 4))
            observations.append(obs)
            rewards.append(reward)
            if terminated:
                reason = info["end_reason"]
                break
        flagged = fn(torch.tensor(np.array(observations))).numpy()
        earned += float(np.abs(rewards).sum())
        if flagged.any():
            lost += float(np.abs(rewards[int(np.argmax(flagged)) + 1:]).sum())
        if reason:
            drops += 1
            below += reason == "drop: object below the grasp"
            assert flagged[-1], reason
            seen = np.flatnonzero(~flagged)
            trailing_run = len(flagged) - 1 - (seen[-1] if len(seen) else -1)
            assert trailing_run <= timeout_steps + 1, (reason, flagged)
    assert drops >= 10 and below >= 1
    assert lost < 0.05 * earned, (lost, earned)
    assert not fn(torch.tensor([[0.0] * 14 + [-0.5] + [0.0] * 5 + [1.0]])).any()  # held, seen
