"""One trained valve policy under the two episode protocols: the Gymnasium env's (every episode
reset: hand open, a random valve angle) and the ROS graph's (no reset: the hand 1 s at its home
pose between episodes, the valve where the last episode left it, as on the robot).

Run: .venv/bin/python bench/episode_protocols.py RUN_DIR [--episodes 20]
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from mopac_core import checkpoint
from mopac_core.agents import make_agent
from mopac_core.config import from_dict
from mopac_core.envs import make_env
from mopac_core.termination import termination_fn

ENV = "OpenHandValve-v0"
HOME_TIME = 1.0  # s at the home pose between episodes (the env node's home_time)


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
    bundle = checkpoint.load(args.run)
    env = make_env(ENV)
    agent = make_agent(env.observation_space.shape[0], env.action_space.shape[0],
                       from_dict(bundle["config"]["agent"]), termination_fn(ENV))
    agent.parts().load_state_dict(bundle["state"]["agent"])
    base = env.unwrapped
    for deterministic in (True, False):
        gym = []
        for i in range(args.episodes):
            obs, _ = env.reset(seed=1000 + i)
            gym.append(episode(env, agent, obs, deterministic))
        graph = []
        env.reset(seed=2000)
        for _ in range(args.episodes):
            base.sim.set_goals(np.zeros(4))
            base.sim.step(HOME_TIME)
            obs = base.task.reset(base.sim.read()).astype(np.float32)
            graph.append(episode(env, agent, obs, deterministic))
        kind = "deterministic" if deterministic else "stochastic"
        print(f"{args.run} {kind}: gym protocol {np.mean(gym):.2f} +- {np.std(gym):.2f}, "
              f"graph protocol {np.mean(graph):.2f} +- {np.std(graph):.2f} "
              f"({args.episodes} episodes each)", flush=True)


if __name__ == "__main__":
    main()
