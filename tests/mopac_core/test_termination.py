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
