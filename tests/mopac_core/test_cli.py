"""Smoke test of the command line: a tiny train, a resume and a plot write their files."""

import csv
import json
import subprocess
import sys

import matplotlib.image


def _run(*args: str) -> str:
    out = subprocess.run([sys.executable, "-m", "mopac_core", *args], capture_output=True,
                         text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    return out.stdout


TINY = ["--set", "random_steps=50", "--set", "epoch_length=50", "--set", "model_train_freq=50",
        "--set", "rollout_start_states=32", "--set", "updates_per_step=1",
        "--set", "mpr.num_samples=4", "--set", "model.max_epochs=2", "--set", "sac.hidden=(32,32)",
        "--eval-episodes", "1"]


def test_train_resume_and_plot(tmp_path):
    run = tmp_path / "run"
    stdout = _run("train", "--env", "InvertedPendulum-v5", "--algo", "mopac", "--steps", "100",
                  "--out", str(run), *TINY)
    assert "epoch   2 | steps 100/100" in stdout
    assert (run / "checkpoint.pt").stat().st_size > 0
    assert json.loads((run / "config.json").read_text())["agent"]["mpr"]["num_samples"] == 4

    _run("train", "--resume", str(run), "--steps", "150")
    with (run / "progress.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert [int(r["env_steps"]) for r in rows] == [50, 100, 150]
    assert rows[-1]["model/holdout_mse"] and rows[-1]["mpr/improvement"]

    png = tmp_path / "curve.png"
    _run("plot", str(tmp_path), "--out", str(png))
    image = matplotlib.image.imread(png)
    assert image.shape[0] > 100 and image.shape[1] > 100
