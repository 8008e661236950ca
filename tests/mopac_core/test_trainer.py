"""SAC learns InvertedPendulum-v5 far above a random policy in a short run."""

import numpy as np

from mopac_core.config import preset
from mopac_core.envs import make_env
from mopac_core.trainer import TrainConfig, Trainer


def random_policy_return(env_id: str, episodes: int = 10, seed: int = 0) -> float:
    env = make_env(env_id)
    rng = np.random.default_rng(seed)
    returns = []
    for i in range(episodes):
        env.reset(seed=seed + i)
        done, total = False, 0.0
        while not done:
            _, r, terminated, truncated, _ = env.step(rng.uniform(-1, 1, env.action_space.shape))
            total += float(r)
            done = terminated or truncated
        returns.append(total)
    return float(np.mean(returns))


def test_sac_learns_inverted_pendulum(tmp_path):
    env_id = "InvertedPendulum-v5"
    baseline = random_policy_return(env_id)
    cfg = TrainConfig(env=env_id, algo="sac", steps=1500, seed=0, out=str(tmp_path),
                      eval_episodes=5)
    row = Trainer(cfg, preset(env_id, "sac", random_steps=500, epoch_length=500),
                  quiet=True).run()
    assert baseline < 15
    assert row["eval/return"] > 4 * baseline, (row["eval/return"], baseline)
