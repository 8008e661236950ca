"""Smoke test of the command line: a tiny train, a resume and a plot write their files; a resume
with other settings or a damaged checkpoint is refused in one line; snapshots keep the
checkpoints of the epochs asked for."""

import csv
import json
import subprocess
import sys

import matplotlib.image

from mopac_core import checkpoint


def _run(*args: str, code: int = 0) -> subprocess.CompletedProcess:
    out = subprocess.run([sys.executable, "-m", "mopac_core", *args], capture_output=True,
                         text=True, timeout=600)
    assert out.returncode == code, out.stderr
    return out


TINY = ["--set", "random_steps=50", "--set", "epoch_length=50", "--set", "model_train_freq=50",
        "--set", "rollout_start_states=32", "--set", "updates_per_step=1",
        "--set", "mpr.num_samples=4", "--set", "model.max_epochs=2", "--set", "sac.hidden=(32,32)",
        "--eval-episodes", "1"]


def test_train_resume_and_plot(tmp_path):
    run = tmp_path / "run"
    stdout = _run("train", "--env", "InvertedPendulum-v5", "--algo", "mopac", "--steps", "100",
                  "--out", str(run), "--snapshot-every", "50", *TINY).stdout
    assert "epoch   2 | steps 100/100" in stdout
    # the epochs' checkpoints kept: the one at 50 steps holds the first epoch's row only
    assert sorted(p.name for p in run.glob("checkpoint*.pt")) == [
        "checkpoint.pt", "checkpoint_100.pt", "checkpoint_50.pt"]
    assert checkpoint.load(run / "checkpoint_50.pt")["state"]["run"]["rows"] == 1
    assert (run / "checkpoint_100.pt").read_bytes() == (run / "checkpoint.pt").read_bytes()
    assert "MPR precision: float32 (mpr.bf16=False)" in stdout
    assert (run / "checkpoint.pt").stat().st_size > 0
    assert json.loads((run / "config.json").read_text())["agent"]["mpr"]["num_samples"] == 4

    # a resume asking for another task, algorithm or setting is refused, naming each
    before = (run / "checkpoint.pt").read_bytes(), (run / "progress.csv").read_text()
    refused = _run("train", "--resume", str(run), "--steps", "150", "--env", "Hopper-v5",
                   "--algo", "sac", "--set", "mpr.num_samples=50", "--set", "model.max_epochs=2",
                   code=2).stderr
    assert refused.count("\n") == 1 and "Traceback" not in refused
    assert "env: checkpoint 'InvertedPendulum-v5', requested 'Hopper-v5'" in refused
    assert "algo: checkpoint 'mopac', requested 'sac'" in refused
    assert "agent.mpr.num_samples: checkpoint 4, requested 50" in refused
    assert "max_epochs" not in refused and "--keep-checkpoint-settings" in refused
    assert before == ((run / "checkpoint.pt").read_bytes(), (run / "progress.csv").read_text())

    # a damaged checkpoint: one line naming the file and what is wrong
    (run / "checkpoint.pt").write_bytes(before[0][: len(before[0]) // 2])
    damaged = _run("train", "--resume", str(run), code=2).stderr
    assert damaged == f"error: {run / 'checkpoint.pt'}: truncated or corrupt checkpoint " \
                      "(File is not a zip file)\n"
    (run / "checkpoint.pt").write_bytes(before[0])

    # asked for: the checkpoint's settings win; steps and threads may change
    stdout = _run("train", "--resume", str(run), "--steps", "150", "--algo", "sac", "--threads",
                  "2", "--snapshot-every", "0", "--keep-checkpoint-settings").stdout
    assert "keeping the checkpoint's settings: algo: checkpoint 'mopac', requested 'sac'" in stdout
    assert "training mopac on InvertedPendulum-v5 for 150 steps" in stdout
    with (run / "progress.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert [int(r["env_steps"]) for r in rows] == [50, 100, 150]
    assert not (run / "checkpoint_150.pt").exists()  # snapshots turned off for the resume
    assert rows[-1]["model/holdout_mse"] and rows[-1]["mpr/improvement"]

    png = tmp_path / "curve.png"
    _run("plot", str(tmp_path), "--out", str(png))
    image = matplotlib.image.imread(png)
    assert image.shape[0] > 100 and image.shape[1] > 100


def test_snapshots_need_a_multiple_of_the_epoch(tmp_path):
    refused = _run("train", "--env", "InvertedPendulum-v5", "--algo", "sac", "--steps", "100",
                   "--out", str(tmp_path / "run"), "--snapshot-every", "75", *TINY,
                   code=2).stderr
    assert refused == ("error: snapshot_every 75: a checkpoint is saved every epoch of 50 env "
                       "steps, so snapshots need a multiple of 50 (or 0)\n")
    assert not (tmp_path / "run" / "checkpoint.pt").exists()
