"""Re-evaluate the final policy of finished runs on more episodes than the per-epoch evaluation.

The study's per-epoch evaluation has 5 episodes (std over them 0.6-5 rad on the valve); this
runs N fresh deterministic episodes from a fixed seed with each run's final checkpoint. The run
folders are only read (each is copied to a temporary folder and resumed there).

Run: nice -n 10 .venv/bin/python bench/eval_final.py RUN... [--episodes 30] [--seed 123456]
"""

from __future__ import annotations

import argparse
import shutil
import tempfile

import numpy as np

from mopac_core.trainer import Trainer


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", nargs="+", help="run folders with checkpoint.pt")
    parser.add_argument("--episodes", type=int, default=30)
    parser.add_argument("--seed", type=int, default=123_456)
    args = parser.parse_args()
    for run in args.runs:
        with tempfile.TemporaryDirectory() as tmp:
            shutil.copytree(run, tmp, dirs_exist_ok=True)
            trainer = Trainer.resume(tmp, quiet=True)
            trainer.eval_env.reset(seed=args.seed)
            r = np.array(trainer.evaluate(args.episodes))
            half = 1.96 * r.std(ddof=1) / np.sqrt(len(r))
            print(f"{run}: {trainer.agent.env_steps} steps, {len(r)} episodes: mean "
                  f"{r.mean():.2f} +- {half:.2f} (95 % CI), min {r.min():.2f} max {r.max():.2f}",
                  flush=True)


if __name__ == "__main__":
    main()
