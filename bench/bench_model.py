"""Dynamics-model throughput against this machine's own sgemm rate, and one full MPR.

1. sgemm: 2048 x 2048 float32 matmul, GFLOP/s.
2. Ensemble forward (7 members x 4 hidden layers x 200, Hopper-sized 14 -> 2 x 12), all
   members on a batch per member, GFLOP/s and its fraction of sgemm.
3. One MPR as the paper runs it: 10,000 start states x 100 samples x horizon 5 (policy 2 x 256,
   one elite member per start state, V terminal), wall time, in float32 and with
   `mpr.bf16` (bfloat16 autocast; AMX on this CPU).
Run: .venv/bin/python bench/bench_model.py [--threads 1 2] [--skip-mpr]
"""

from __future__ import annotations

import argparse
import itertools
import time

import torch

from mopac_core.ensemble import ProbabilisticEnsemble
from mopac_core.model_rollout import ModelEnv
from mopac_core.mpr import MPRConfig, model_predictive_rollouts
from mopac_core.sac import SAC
from mopac_core.termination import termination_fn

OBS, ACT = 11, 3


def _best_of(fn, repeats: int = 5) -> float:
    fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def sgemm_gflops(n: int = 2048) -> float:
    a, b = torch.randn(n, n), torch.randn(n, n)
    return 2 * n**3 / _best_of(lambda: a @ b) / 1e9


def ensemble_gflops(batch: int = 8192) -> float:
    model = ProbabilisticEnsemble(OBS, ACT)
    x = torch.randn(model.cfg.members, batch, OBS + ACT)
    dims = [OBS + ACT, *[model.cfg.hidden] * model.cfg.layers, 2 * (OBS + 1)]
    flops = 2 * model.cfg.members * batch * sum(i * o for i, o in itertools.pairwise(dims))
    with torch.no_grad():
        return flops / _best_of(lambda: model(x)) / 1e9


def mpr_seconds(start_states: int = 10_000, samples: int = 100, horizon: int = 5,
                bf16: bool = False) -> float:
    model = ProbabilisticEnsemble(OBS, ACT)
    sac = SAC(OBS, ACT)
    env = ModelEnv(model, termination_fn("HalfCheetah-v5"))  # no termination: full horizon
    start = torch.randn(start_states, OBS)
    cfg = MPRConfig(num_samples=samples, bf16=bf16)
    t = time.perf_counter()
    rollout, _ = model_predictive_rollouts(env, sac.policy, sac.terminal_value, start, horizon,
                                           0.99, cfg)
    assert len(rollout) == start_states * horizon
    return time.perf_counter() - t


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--skip-mpr", action="store_true")
    args = parser.parse_args()
    print(f"{'threads':>7} | {'sgemm GFLOP/s':>13} | {'ensemble GFLOP/s':>16} | {'fraction':>8}"
          f" | {'MPR 10k x 100 x 5':>17} | {'same, bf16':>10}")
    for threads in args.threads:
        torch.set_num_threads(threads)
        peak, ens = sgemm_gflops(), ensemble_gflops()
        mpr, mpr_bf16 = ((float("nan"), float("nan")) if args.skip_mpr
                         else (mpr_seconds(), mpr_seconds(bf16=True)))
        print(f"{threads:>7} | {peak:13.1f} | {ens:16.1f} | {ens / peak:8.0%} | {mpr:15.1f} s"
              f" | {mpr_bf16:8.1f} s", flush=True)


if __name__ == "__main__":
    main()
