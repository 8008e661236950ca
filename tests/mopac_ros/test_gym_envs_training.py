"""Smoke test: the training CLI learns on the simulated hand and resumes from its checkpoint."""

from __future__ import annotations

import csv
import subprocess
import sys

TINY = ["--set", "random_steps=50", "--set", "epoch_length=50", "--set", "model_train_freq=50",
        "--set", "rollout_start_states=32", "--set", "updates_per_step=1",
        "--set", "mpr.num_samples=4", "--set", "model.max_epochs=2", "--set", "sac.hidden=(32,32)",
        "--eval-episodes", "1", "--threads", "1"]


def train(*args: str) -> str:
    out = subprocess.run([sys.executable, "-m", "mopac_core", "train", *args],
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    return out.stdout


def test_mopac_trains_on_the_valve_and_resumes_mid_episode(tmp_path):
    run = tmp_path / "run"
    stdout = train("--env", "OpenHandValve-v0", "--algo", "mopac", "--steps", "75",
                   "--out", str(run), *TINY)
    assert "steps 75/75" in stdout
    train("--resume", str(run), "--steps", "150")  # step 25 of the 2nd episode: env_state restored
    with (run / "progress.csv").open() as f:
        rows = list(csv.DictReader(f))
    steps = [int(r["env_steps"]) for r in rows]
    assert steps[0] == 50 and steps[-1] == 150 and steps == sorted(steps)
    assert rows[-1]["model/holdout_mse"] and rows[-1]["mpr/improvement"]  # MoPAC's model and MPR
