"""Learning curves: mean and spread over seeds, one line per algorithm, one panel per task."""

from __future__ import annotations

import csv
import json
from collections import defaultdict
from pathlib import Path

import numpy as np


def find_runs(paths: list[str | Path]) -> list[Path]:
    """Run folders (holding progress.csv and config.json) at or below the given paths."""
    runs = []
    for p in map(Path, paths):
        runs += sorted(c.parent for c in p.rglob("progress.csv") if (c.parent / "config.json")
                       .exists()) if p.is_dir() else []
    return runs


def load_curve(run: Path, metric: str = "eval/return") -> tuple[np.ndarray, np.ndarray]:
    """(env_steps [T], metric [T]) of one run."""
    with (run / "progress.csv").open(newline="") as f:
        rows = [r for r in csv.DictReader(f) if r.get(metric)]
    return (np.array([float(r["env_steps"]) for r in rows]),
            np.array([float(r[metric]) for r in rows]))


def plot_runs(paths: list[str | Path], out: str | Path, metric: str = "eval/return") -> Path:
    """Write a PNG of `metric` against env steps for every run under `paths`."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups: dict[str, dict[str, list[tuple[np.ndarray, np.ndarray]]]] = defaultdict(
        lambda: defaultdict(list))
    runs = find_runs(paths)
    if not runs:
        raise FileNotFoundError(f"no runs (progress.csv + config.json) under {paths}")
    for run in runs:
        train = json.loads((run / "config.json").read_text())["train"]
        groups[train["env"]][train["algo"]].append(load_curve(run, metric))
    fig, axes = plt.subplots(1, len(groups), figsize=(5.5 * len(groups), 4), squeeze=False)
    for ax, (env, algos) in zip(axes[0], sorted(groups.items())):
        for algo, curves in sorted(algos.items()):
            n = min(len(x) for x, _ in curves)
            x = curves[0][0][:n]
            ys = np.stack([y[:n] for _, y in curves])
            mean = ys.mean(0)
            ax.plot(x, mean, label=f"{algo} ({len(curves)} seed{'s' * (len(curves) > 1)})")
            if len(curves) > 1:
                ax.fill_between(x, ys.min(0), ys.max(0), alpha=0.2)
        ax.set_title(env)
        ax.set_xlabel("environment steps")
        ax.set_ylabel(metric)
        ax.grid(alpha=0.3)
        ax.legend()
    return save_figure(fig, out)


def save_figure(fig, out: str | Path) -> Path:
    """Lay out, write (creating the folder) and close a figure; return its path."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out
