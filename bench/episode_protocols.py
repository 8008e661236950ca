"""One trained valve policy under the two episode protocols: every episode restarted (a seeded
`reset(seed=...)`: hand open, a random valve angle; the Gymnasium env's protocol before
2026-12-17) and the ROS graph's (a plain `reset()`: the hand HOME_TIME s at its home pose, the
valve where the last episode left it, as on the robot; the Gymnasium env's protocol since).

Run: .venv/bin/python bench/episode_protocols.py RUN_DIR [--episodes 20]
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from mopac_core.envs import make_env
from mopac_core.trainer import load_agent

ENV = "OpenHandValve-v0"


def episode(env, agent, obs: np.ndarray, deterministic: bool) -> float:
    total = 0.0
    for _ in range(50):
        obs, reward, *_ = env.step(agent.act(obs, deterministic))
        total += float(reward)
    return total


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run", help="run folder of an OpenHandValve-v0 run (only read)")
    parser.add_argument("--episodes", type=int, default=20)
    args = parser.parse_args()
    torch.set_num_threads(1)
    agent, env_id = load_agent(args.run)
    if env_id != ENV:
        raise SystemExit(f"{args.run}: a run on {env_id}, not {ENV}")
    env = make_env(ENV)
    for deterministic in (True, False):
        restarted = []
        for i in range(args.episodes):
            obs, _ = env.reset(seed=1000 + i)
            restarted.append(episode(env, agent, obs, deterministic))
        graph = []
        env.reset(seed=2000)
        for _ in range(args.episodes):
            obs, _ = env.reset()
            graph.append(episode(env, agent, obs, deterministic))
        kind = "deterministic" if deterministic else "stochastic"
        print(f"{args.run} {kind}: restarted {np.mean(restarted):.2f} +- {np.std(restarted):.2f}, "
              f"graph protocol {np.mean(graph):.2f} +- {np.std(graph):.2f} "
              f"({args.episodes} episodes each)", flush=True)


if __name__ == "__main__":
    main()
