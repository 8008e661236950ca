"""SAC gradient step (batch 256, 2 x 256 networks, Hopper-sized 11/3 dims): ours vs
Stable-Baselines3's SAC, side by side in one run, at 1 and 2 torch threads.

Both time sampling a batch from their replay buffer plus one full update (critics, actor,
temperature, targets). Run: .venv/bin/python bench/bench_sac.py [--steps 300]
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np
import torch

from mopac_core.agents import SACAgent
from mopac_core.config import preset

OBS, ACT, BATCH = 11, 3, 256


def time_ours(steps: int) -> float:
    agent = SACAgent(OBS, ACT, preset("Hopper-v5", "sac", random_steps=0))
    rng = np.random.default_rng(0)
    agent.env_buffer.add(rng.normal(size=(10_000, OBS)), rng.uniform(-1, 1, (10_000, ACT)),
                         rng.normal(size=10_000), rng.normal(size=(10_000, OBS)),
                         np.zeros(10_000))
    for _ in range(20):
        agent.sac.update(agent._batch())
    start = time.perf_counter()
    for _ in range(steps):
        agent.sac.update(agent._batch())
    return (time.perf_counter() - start) / steps


def time_sb3(steps: int) -> float:
    from stable_baselines3 import SAC

    env = gym.make("Hopper-v5")
    model = SAC("MlpPolicy", env, batch_size=BATCH, learning_starts=0, buffer_size=20_000,
                policy_kwargs={"net_arch": [256, 256]}, device="cpu", verbose=0)
    rng = np.random.default_rng(0)
    for _ in range(10_000):
        model.replay_buffer.add(rng.normal(size=(1, OBS)), rng.normal(size=(1, OBS)),
                                rng.uniform(-1, 1, (1, ACT)), rng.normal(size=1),
                                np.zeros(1), [{}])
    model._setup_learn(total_timesteps=1)
    model.train(gradient_steps=20, batch_size=BATCH)
    start = time.perf_counter()
    model.train(gradient_steps=steps, batch_size=BATCH)
    return (time.perf_counter() - start) / steps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--steps", type=int, default=300)
    args = parser.parse_args()
    print(f"SAC gradient step, batch {BATCH}, 2x256, obs {OBS}, act {ACT}")
    print(f"{'threads':>7} | {'ours ms':>8} | {'SB3 ms':>8} | ours/SB3")
    for threads in (1, 2):
        torch.set_num_threads(threads)
        ours, sb3 = time_ours(args.steps), time_sb3(args.steps)
        print(f"{threads:>7} | {ours * 1e3:8.2f} | {sb3 * 1e3:8.2f} | {ours / sb3:.2f}")


if __name__ == "__main__":
    main()
