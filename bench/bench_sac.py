"""SAC gradient step (batch 256, 2 x 256 networks, Hopper-sized 11/3 dims): ours vs
Stable-Baselines3's SAC, side by side in one run, at 1 and 2 torch threads.

Both time sampling a batch from their replay buffer plus one full update (critics, actor,
temperature, targets). Also counts each update's matmul FLOPs (forward and backward,
`torch.utils.flop_counter`) and sets them against this machine's sgemm rate measured in the same
run, at 2048^2 (peak) and at the updates' own 256^3 size: the time an update would take if every
matmul ran at that rate, a floor no implementation of the same arithmetic goes below. Last,
ours under bf16 autocast (AMX), which is not bound by that floor.
Run: .venv/bin/python bench/bench_sac.py [--steps 300]
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np
import torch
from torch.utils.flop_counter import FlopCounterMode

from mopac_core.agents import SACAgent
from mopac_core.config import preset

OBS, ACT, BATCH = 11, 3, 256


def _flops(fn) -> int:
    with FlopCounterMode(display=False) as counter:
        fn()
    return counter.get_total_flops()


def sgemm_gflops(n: int, repeats: int = 20) -> float:
    a, b = torch.randn(n, n), torch.randn(n, n)
    a @ b
    start = time.perf_counter()
    for _ in range(repeats):
        a @ b
    return 2 * n**3 * repeats / (time.perf_counter() - start) / 1e9


def time_ours(steps: int, bf16: bool = False) -> tuple[float, int]:
    """Seconds per update and its matmul FLOPs; `bf16`: the update under bf16 autocast."""
    agent = SACAgent(OBS, ACT, preset("Hopper-v5", "sac", random_steps=0))
    rng = np.random.default_rng(0)
    agent.env_buffer.add(rng.normal(size=(10_000, OBS)), rng.uniform(-1, 1, (10_000, ACT)),
                         rng.normal(size=10_000), rng.normal(size=(10_000, OBS)),
                         np.zeros(10_000))
    for _ in range(20):
        agent.sac.update(agent._batch())
    flops = _flops(lambda: agent.sac.update(agent._batch()))
    with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
        for _ in range(5):
            agent.sac.update(agent._batch())
        start = time.perf_counter()
        for _ in range(steps):
            agent.sac.update(agent._batch())
    return (time.perf_counter() - start) / steps, flops


def time_sb3(steps: int) -> tuple[float, int]:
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
    flops = _flops(lambda: model.train(gradient_steps=1, batch_size=BATCH))
    start = time.perf_counter()
    model.train(gradient_steps=steps, batch_size=BATCH)
    return (time.perf_counter() - start) / steps, flops


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--steps", type=int, default=300)
    args = parser.parse_args()
    print(f"SAC gradient step, batch {BATCH}, 2x256, obs {OBS}, act {ACT}")
    print(f"{'threads':>7} | {'ours ms':>8} | {'SB3 ms':>8} | ours/SB3 | {'ours MFLOP':>10} | "
          f"{'SB3 MFLOP':>9} | sgemm 2048 / 256 GFLOP/s | ours at 2048 / 256 rate ms | "
          f"1/3 SB3 ms | ours bf16 ms")
    for threads in (1, 2):
        torch.set_num_threads(threads)
        (ours, ours_flops), (sb3, sb3_flops) = time_ours(args.steps), time_sb3(args.steps)
        ours_bf16, _ = time_ours(args.steps, bf16=True)
        peak, small = sgemm_gflops(2048), sgemm_gflops(256, repeats=2000)
        print(f"{threads:>7} | {ours * 1e3:8.2f} | {sb3 * 1e3:8.2f} | {ours / sb3:8.2f} | "
              f"{ours_flops / 1e6:10.0f} | {sb3_flops / 1e6:9.0f} | {peak:10.0f} / {small:5.0f}"
              f"      | {ours_flops / peak / 1e6:12.2f} / {ours_flops / small / 1e6:5.2f}"
              f"     | {sb3 * 1e3 / 3:10.2f} | {ours_bf16 * 1e3:12.2f}")


if __name__ == "__main__":
    main()
