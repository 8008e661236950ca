"""Sample efficiency on Gymnasium MuJoCo: our MoPAC, MBPO and SAC against Stable-Baselines3's SAC,
same seeds, same evaluation protocol, one run folder per (algo, seed); resumable.

Our agents run as `python -m mopac_core train` (a finished run is skipped, a partial one
resumed). SB3's SAC (its defaults, `learning_starts` = our preset's random steps) is evaluated
like ours: `--eval-episodes` deterministic episodes every epoch of the preset. Writes
OUT/ALGO/seedS/progress.csv, OUT/learning_curve.png and a table: eval return at the end and
the first env step at which the eval return reached `--threshold`.

Run: .venv/bin/python bench/bench_sample_efficiency.py --env InvertedPendulum-v5 --steps 3000 \
         --seeds 0 1 2 --threshold 1000 [--algos mopac mbpo sac sb3-sac] [--set key=value ...]
         [--at 1000 2000 3000] [--window 15000 25000] [--report]
A second call with the same arguments trains nothing more and prints the tables again;
`--report` prints them from the runs as they are (also while they train elsewhere).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from mopac_core.config import preset
from mopac_core.logger import CSVLogger
from mopac_core.plot import load_curve, plot_runs

OURS = ("mopac", "mbpo", "sac")


def run_ours(env_id: str, algo: str, seed: int, steps: int, out: Path, overrides: list[str],
             eval_episodes: int) -> None:
    if (out / "checkpoint.pt").exists():
        x, _ = load_curve(out)
        if len(x) and x[-1] >= steps:
            return
        cmd = ["--resume", str(out), "--steps", str(steps)]
    else:
        cmd = ["--env", env_id, "--algo", algo, "--steps", str(steps), "--seed", str(seed),
               "--out", str(out), "--eval-episodes", str(eval_episodes)]
        cmd += [arg for o in overrides for arg in ("--set", o)]
    subprocess.run([sys.executable, "-m", "mopac_core", "train", *cmd], check=True)


def run_sb3(env_id: str, seed: int, steps: int, out: Path, eval_episodes: int) -> None:
    """SB3 SAC with its defaults, evaluated at our epoch boundaries into our CSV format."""
    import torch
    from stable_baselines3 import SAC
    from stable_baselines3.common.callbacks import BaseCallback

    from mopac_core.envs import make_env

    if (out / "progress.csv").exists() and len(load_curve(out)[0]) and \
            load_curve(out)[0][-1] >= steps:
        return
    torch.set_num_threads(1)
    cfg = preset(env_id, "sac")
    out.mkdir(parents=True, exist_ok=True)
    (out / "config.json").write_text(json.dumps(
        {"train": {"env": env_id, "algo": "sb3-sac", "seed": seed, "steps": steps}}))
    logger = CSVLogger(out / "progress.csv")
    eval_env = make_env(env_id)
    eval_env.reset(seed=seed + 10_000)
    started = time.monotonic()

    class Evaluate(BaseCallback):
        def _on_step(self) -> bool:
            n = self.num_timesteps
            if n % cfg.epoch_length == 0 or n == steps:
                returns = []
                for _ in range(eval_episodes):
                    obs, _ = eval_env.reset()
                    done, total = False, 0.0
                    while not done:
                        act, _ = self.model.predict(obs, deterministic=True)
                        obs, rew, term, trunc, _ = eval_env.step(act)
                        total, done = total + float(rew), term or trunc
                    returns.append(total)
                wall = time.monotonic() - started
                row = {"env_steps": n, "epoch": n // cfg.epoch_length,
                       "eval/return": float(np.mean(returns)),
                       "eval/return_std": float(np.std(returns)), "time/wall": wall,
                       "time/sps": n / wall}
                logger.log(row)
                print(f"sb3-sac seed {seed} | steps {n}/{steps} | eval {row['eval/return']:.1f}"
                      f" | {wall:.0f} s", flush=True)
            return True

    model = SAC("MlpPolicy", make_env(env_id), learning_starts=cfg.random_steps, seed=seed,
                device="cpu", verbose=0)
    model.learn(total_timesteps=steps, callback=Evaluate())


def first_reach(x: np.ndarray, y: np.ndarray, threshold: float) -> float:
    hit = np.nonzero(y >= threshold)[0]
    return float(x[hit[0]]) if len(hit) else float("nan")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="InvertedPendulum-v5")
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--seeds", type=int, nargs="+", default=None,
                        help="default 0 1 2; with --report, each algo's seed folders on disk")
    parser.add_argument("--algos", nargs="+", default=[*OURS, "sb3-sac"])
    parser.add_argument("--threshold", type=float, default=1000.0)
    parser.add_argument("--eval-episodes", type=int, default=5)
    parser.add_argument("--at", type=int, nargs="*", default=[],
                        help="also tabulate the eval return at these env steps, with MoPAC's "
                             "ratio to each other algorithm (default: 4 points up to --steps)")
    parser.add_argument("--window", type=int, nargs=2, metavar=("FROM", "TO"),
                        help="also tabulate the mean of the evaluations at env steps FROM..TO "
                             "(steadier than one evaluation when returns swing between epochs)")
    parser.add_argument("--report", action="store_true",
                        help="train nothing: tables and plot from the runs as they are")
    parser.add_argument("--out", default=None, help="default runs/sample_efficiency/ENV")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="override for our model-based agents (mopac, mbpo)")
    args = parser.parse_args()
    out = Path(args.out or f"runs/sample_efficiency/{args.env}")
    train_seeds = args.seeds or [0, 1, 2]
    seeds = {a: seed_folders(out / a) if args.report and not args.seeds else train_seeds
             for a in args.algos}
    for seed in [] if args.report else train_seeds:
        for algo in args.algos:
            folder = out / algo / f"seed{seed}"
            print(f"== {args.env} {algo} seed {seed} -> {folder}", flush=True)
            if algo == "sb3-sac":
                run_sb3(args.env, seed, args.steps, folder, args.eval_episodes)
            else:
                overrides = args.set if algo in ("mopac", "mbpo") else []
                run_ours(args.env, algo, seed, args.steps, folder, overrides, args.eval_episodes)
    print(plot_runs([out], out / "learning_curve.png"))
    print(f"\n{args.env}, {args.steps} env steps, seeds {seeds}, threshold "
          f"{args.threshold:g} (final: each run's last evaluation)")
    print(f"{'algo':>8} | {'final eval (mean +- std)':>24} | {'steps to threshold':>22} | "
          f"{'wall s':>7}")
    curves = {(a, s): load_curve(out / a / f"seed{s}") for a in args.algos for s in seeds[a]}
    for algo in args.algos:
        finals, reach, walls = [], [], []
        for seed in seeds[algo]:
            x, y = curves[algo, seed]
            _, wall = load_curve(out / algo / f"seed{seed}", "time/wall")
            finals.append(y[-1])
            reach.append(first_reach(x, y, args.threshold))
            walls.append(wall[-1])
        reached = [r for r in reach if np.isfinite(r)]
        reach_text = (f"{np.mean(reached):.0f} ({len(reached)}/{len(reach)} seeds)" if reached
                      else f"not reached (0/{len(reach)})")
        print(f"{algo:>8} | {np.mean(finals):12.1f} +- {np.std(finals):9.1f} | "
              f"{reach_text:>22} | {np.mean(walls):7.0f}")
    at = args.at or [args.steps * k // 4 for k in (1, 2, 3, 4)]
    columns = {f"{n}": {a: [returns_at(*curves[a, s], n) for s in seeds[a]]
                        for a in args.algos} for n in at}
    if args.window:
        lo, hi = args.window
        columns[f"mean {lo}-{hi}"] = {a: [window_mean(*curves[a, s], lo, hi)
                                          for s in seeds[a]] for a in args.algos}
    print_at_steps(columns, seeds)


def seed_folders(folder: Path) -> list[int]:
    """The seeds N of the folder's seedN runs, ascending."""
    return sorted(int(d.name[4:]) for d in folder.glob("seed*") if d.name[4:].isdigit())


def returns_at(x: np.ndarray, y: np.ndarray, step: int) -> float:
    """Of a curve (env steps x, eval returns y): the return of the last evaluation at or before
    env step `step`; NaN before the first evaluation or past the run's last one (still
    training)."""
    last = int(np.searchsorted(x, step, side="right")) - 1
    return float(y[last]) if last >= 0 and step <= x[-1] else float("nan")


def window_mean(x: np.ndarray, y: np.ndarray, lo: int, hi: int) -> float:
    """Of a curve: the mean return of the evaluations at env steps lo..hi; NaN until the run
    reached hi."""
    inside = (x >= lo) & (x <= hi)
    return float(y[inside].mean()) if len(x) and x[-1] >= hi and inside.any() else float("nan")


def print_at_steps(columns: dict[str, dict[str, list[float]]],
                   seeds: dict[str, list[int]]) -> None:
    """Per column (an env step or a window), each algo's value per seed and mean over seeds
    (NaN unless every seed has it), then MoPAC's ratio of means to each other algo."""
    algos = list(seeds)
    means = {a: [float(np.mean(col[a])) for col in columns.values()] for a in algos}
    print("\neval return at equal env steps (per seed, and the mean over seeds)")
    print(f"{'algo':>16} | " + " | ".join(f"{name:>11}" for name in columns))
    for algo in algos:
        if len(seeds[algo]) > 1:
            for i, seed in enumerate(seeds[algo]):
                print(f"{f'{algo} seed {seed}':>16} | "
                      + " | ".join(f"{col[algo][i]:11.1f}" for col in columns.values()))
        print(f"{f'{algo} mean':>16} | " + " | ".join(f"{v:11.1f}" for v in means[algo]))
    if "mopac" in means:
        for algo in (a for a in algos if a != "mopac"):
            ratios = [m / o if o > 0 else float("nan")
                      for m, o in zip(means["mopac"], means[algo], strict=True)]
            print(f"{'mopac / ' + algo:>16} | " + " | ".join(f"{r:11.2f}" for r in ratios))


if __name__ == "__main__":
    main()
