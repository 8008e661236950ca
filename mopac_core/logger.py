"""Run logging: one CSV row and one progress line per epoch.

Metric names (CSV columns) follow the paper's symbols; all are defined in docs/metrics.md.
"""

from __future__ import annotations

import csv
import os
import sys
from pathlib import Path
from typing import TextIO

COLUMNS = (
    "env_steps", "epoch", "eval/return", "eval/return_std", "train/return", "train/episodes",
    "model/holdout_mse", "model/new_data_mse", "model/train_loss", "model/epochs", "sac/q_loss",
    "sac/v_loss", "sac/pi_loss", "sac/alpha", "sac/entropy", "mpr/return", "mpr/sample_return",
    "mpr/improvement", "mpr/selection_gain", "mpr/replay_loss", "mpr/weight_max",
    "train/real_ratio", "rollout/horizon", "rollout/transitions", "buffer/env", "buffer/model",
    "time/wall", "time/sps",
)


class CSVLogger:
    """Appends rows with fixed COLUMNS to `path`; missing values are left empty, a key not in
    COLUMNS raises ValueError (so no metric computed is dropped unseen).

    `keep_rows` None starts a new log (header only); n continues a resumed run's log: its first
    n rows, those logged before the checkpoint, are kept and any later ones dropped."""

    def __init__(self, path: Path, keep_rows: int | None = None):
        self.path = Path(path)
        rows: list[dict[str, str]] = []
        if keep_rows is not None and self.path.exists():
            with self.path.open(newline="") as f:
                rows = list(csv.DictReader(f))[:keep_rows]
        tmp = self.path.with_suffix(".tmp")
        with tmp.open("w", newline="") as f:
            writer = csv.DictWriter(f, COLUMNS)
            writer.writeheader()
            writer.writerows(rows)
        os.replace(tmp, self.path)  # a crash while rewriting loses no row

    def log(self, row: dict[str, float]) -> None:
        with self.path.open("a", newline="") as f:
            csv.DictWriter(f, COLUMNS).writerow(row)


def progress_line(row: dict[str, float], total_steps: int, out: TextIO | None = None) -> None:
    """epoch 3 | steps 3000/25000 | eval 812.4 +- 31.0 | model mse 0.0123 | q 1.23 | 58 s

    Shows what `row` holds: no total when `total_steps` is 0, no eval without `eval/return`,
    `updates` (gradient steps) and the step rate `time/sps` when given. `out`: sys.stdout."""
    parts = [f"epoch {int(row['epoch']):3d}",
             f"steps {int(row['env_steps'])}" + (f"/{total_steps}" if total_steps else "")]
    if "eval/return" in row:
        parts.append(f"eval {row['eval/return']:8.1f} "
                     f"+- {row.get('eval/return_std', float('nan')):.1f}")
    if "updates" in row:
        parts.append(f"updates {int(row['updates'])}")
    if "model/holdout_mse" in row:
        parts.append(f"model mse {row['model/holdout_mse']:.4g}")
    if "sac/q_loss" in row:
        parts.append(f"q {row['sac/q_loss']:.3g} alpha {row['sac/alpha']:.3g}")
    if "mpr/improvement" in row:
        parts.append(f"mpr {row['mpr/improvement']:+.3g}")
    wall = f"{row['time/wall']:.0f} s"
    parts.append(f"{wall} ({row['time/sps']:.1f} steps/s)" if "time/sps" in row else wall)
    print(" | ".join(parts), file=out or sys.stdout, flush=True)
