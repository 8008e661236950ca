"""The study runner: a tiny two-algorithm study writes its CSVs, summary and plot, an
interrupted study continues where it stopped (finished runs skipped, a partial run resumed,
with snapshots if asked), and its archive without checkpoints summarises the same and, put
back, is not trained again."""

import argparse
import csv
import json
import math
import os
import signal
import subprocess
import sys
import time

import matplotlib.image
import numpy as np
import pytest

from mopac_core import checkpoint
from mopac_core.logger import CSVLogger
from mopac_study import study

TINY = ["--set", "random_steps=50", "--set", "epoch_length=50", "--set", "model_train_freq=50",
        "--set", "rollout_start_states=32", "--set", "updates_per_step=1",
        "--set", "mpr.num_samples=4", "--set", "model.max_epochs=2",
        "--set", "sac.hidden=(32,32)", "--eval-episodes", "1"]
STEPS = 300


def _study(out, *extra: str) -> list[str]:
    return [sys.executable, "-m", "mopac_study", "tasks", "--tasks",
            "InvertedPendulum-v5", "--algos", "sac,mopac", "--seeds", "1", "--steps", str(STEPS),
            "--out", str(out), "--threshold", "InvertedPendulum-v5=5", *TINY, *extra]


def _rows(run) -> list[dict[str, str]]:
    with (run / "progress.csv").open() as f:
        return list(csv.DictReader(f))


def _checkpoint_steps(run) -> int:
    if not (run / "checkpoint.pt").exists():
        return 0
    return checkpoint.load(run)["state"]["agent"]["counts"]["env_steps"]  # never half-written


def test_study_writes_results_and_resumes_after_a_kill(tmp_path):
    out = tmp_path / "study"
    sac, mopac = out / "InvertedPendulum-v5" / "sac" / "seed0", out / "InvertedPendulum-v5" / \
        "mopac" / "seed0"
    proc = subprocess.Popen(_study(out), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)
    try:
        deadline = time.monotonic() + 300
        while _checkpoint_steps(mopac) < 100 and proc.poll() is None:
            assert time.monotonic() < deadline, "mopac run never logged two epochs"
            time.sleep(0.05)
        os.killpg(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=60)
    killed_at = _checkpoint_steps(mopac)
    assert 100 <= killed_at < STEPS, "the study finished before it could be interrupted"
    assert _checkpoint_steps(sac) == STEPS
    sac_checkpoint_mtime = (sac / "checkpoint.pt").stat().st_mtime_ns

    done = subprocess.run(_study(out, "--snapshot-every", "100"), capture_output=True,
                          text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    # the resumed run keeps its checkpoints from now on (the resume takes the setting); the
    # finished one is not touched
    assert (mopac / f"checkpoint_{STEPS}.pt").exists() and not list(sac.glob("checkpoint_*"))
    assert f"{sac}: done ({STEPS} steps), skipped" in done.stdout
    assert f"{mopac}: resumed at {killed_at} steps, now {STEPS} steps" in done.stdout
    assert (sac / "checkpoint.pt").stat().st_mtime_ns == sac_checkpoint_mtime
    for run in (sac, mopac):  # one row per epoch, none lost or repeated by the interruption
        assert [int(r["env_steps"]) for r in _rows(run)] == list(range(50, STEPS + 1, 50))
    assert float(_rows(mopac)[-1]["time/wall"]) > float(_rows(mopac)[0]["time/wall"])

    with (out / "summary.csv").open() as f:
        summary = {r["algo"]: r for r in csv.DictReader(f)}
    assert set(summary) == {"sac", "mopac"}
    for algo, run in (("sac", sac), ("mopac", mopac)):
        row, log = summary[algo], _rows(run)
        assert row["seeds"] == "1" and row["env_steps"] == str(STEPS)
        assert float(row["final_return"]) == pytest.approx(float(log[-1]["eval/return"]),
                                                           abs=1e-3)
        first = next((int(r["env_steps"]) for r in log if float(r["eval/return"]) >= 5), None)
        assert row["steps_to_threshold_per_seed"] == (str(first) if first else "-")
        cached = json.loads((run / "eval_final.json").read_text())  # 30 fresh episodes
        assert cached["env_steps"] == STEPS and len(cached["returns"]) == study.FINAL_EPISODES
        assert float(row["final30_return"]) == pytest.approx(np.mean(cached["returns"]),
                                                             abs=1e-3)
    table = (out / "summary.md").read_text()
    assert f"| InvertedPendulum-v5 | mopac | 1 | {STEPS} | 5.0 |" in table
    assert "MoPAC steps to threshold / sac's" in table
    image = matplotlib.image.imread(out / "InvertedPendulum-v5.png")
    assert image.shape[0] > 200 and image.shape[1] > 300

    other = subprocess.run(_study(out, "--set", "updates_per_step=2"), capture_output=True,
                           text=True, timeout=600)
    assert other.returncode != 0 and "other settings than this study" in other.stderr

    # the archive (no checkpoints) gives the same summary; without a final evaluation it refuses
    kept = tmp_path / "kept"
    archived = subprocess.run(_study(out, "--summary-only", "--archive", str(kept)),
                              capture_output=True, text=True, timeout=600)
    assert archived.returncode == 0, archived.stderr
    assert not list(kept.rglob("checkpoint.pt")) and (kept / mopac.relative_to(out) /
                                                      "eval_final.json").exists()
    again = subprocess.run(_study(kept, "--summary-only"), capture_output=True, text=True,
                           timeout=600)
    assert again.returncode == 0, again.stderr
    assert (kept / "summary.csv").read_text() == (out / "summary.csv").read_text()
    # put back on a new machine, the archived finished runs are not trained again
    logs = {p: p.read_bytes() for p in kept.rglob("progress.csv")}
    moved = subprocess.run(_study(kept), capture_output=True, text=True, timeout=600)
    assert moved.returncode == 0, moved.stderr
    assert moved.stdout.count("skipped") == 2 and not list(kept.rglob("checkpoint.pt"))
    assert {p: p.read_bytes() for p in kept.rglob("progress.csv")} == logs
    (kept / sac.relative_to(out) / "eval_final.json").unlink()
    lost = subprocess.run(_study(kept, "--summary-only"), capture_output=True, text=True,
                          timeout=600)
    assert lost.returncode != 0 and "neither a checkpoint nor an eval_final.json" in lost.stderr
    # nor is a run whose log cannot be continued trained over (it would lose the log)
    retrain = subprocess.run(_study(kept), capture_output=True, text=True, timeout=600)
    assert retrain.returncode != 0 and "cannot be continued" in retrain.stderr
    assert {p: p.read_bytes() for p in kept.rglob("progress.csv")} == logs


def _fake_run(folder, returns: list[float], walls: list[float], final30: float = 0.0) -> None:
    """A run's log and (as an archived run has) its final evaluation, all returns `final30`."""
    folder.mkdir(parents=True)
    log = CSVLogger(folder / "progress.csv")
    for i, (ret, wall) in enumerate(zip(returns, walls, strict=True)):
        log.log({"env_steps": 250 * (i + 1), "epoch": i + 1, "eval/return": ret,
                 "time/wall": wall})
    (folder / "eval_final.json").write_text(json.dumps({
        "env_steps": 250 * len(returns), "episodes": study.FINAL_EPISODES,
        "seed": study.FINAL_SEED, "starts": "seeded restart per episode",
        "returns": [final30] * study.FINAL_EPISODES}))


def test_summary_counts_seeds_reaching_the_threshold_and_the_interval(tmp_path):
    specs = study.plan(["valve"], ["mopac"], [0, 1, 2, 3], 750, tmp_path)
    _fake_run(tmp_path / "valve/mopac/seed0", [1.0, 4.5, 3.0], [10, 20, 30], 5.0)
    _fake_run(tmp_path / "valve/mopac/seed1", [0.0, 2.0, 4.0], [10, 20, 40], 6.0)
    _fake_run(tmp_path / "valve/mopac/seed2", [0.0, 1.0, 2.0], [10, 20, 50], 7.0)
    _fake_run(tmp_path / "valve/mopac/seed3", [5.0], [10])  # unfinished: not averaged in
    [row] = study.summarize(specs)
    assert row["seeds"] == 3 and row["partial"] == 1 and row["env_steps"] == 750
    assert row["reached"] == "2/3" and row["steps_to_threshold_per_seed"] == "500 750 -"
    assert row["steps_to_threshold"] == 625 and row["threshold"] == 4.0
    assert row["final_return"] == 3.0  # mean of 3, 4, 2; t(2) = 4.303, std 1
    assert row["final_ci95_high"] == pytest.approx(3.0 + 4.303 / math.sqrt(3), abs=1e-3)
    assert row["wall_s_per_run"] == 40 and row["wall_s_total"] == 120
    assert row["final30_return"] == 6.0 and row["final30_per_seed"] == "5.000 6.000 7.000"
    assert study.plot_task(specs, "valve", tmp_path / "valve.png", 4.0).exists()
    _, md = study.write_summary([row], tmp_path)
    assert "| valve | mopac | 3 (+1 unfinished) | 750 | 4.0 | 2/3 | 625 (500 750 -) |" in \
        md.read_text()


def test_second_ablations_get_a_panel_of_their_own_beside_mopac_and_mpr_off():
    def spec(algo: str, arm: str = "") -> study.RunSpec:
        return study.RunSpec("gaiting", "OpenHandGaiting-v0", algo, 0, 100, f"/runs/{arm or algo}",
                             arm=arm)

    specs = [spec("mopac"), spec("sac"), spec("mopac", study.MPR_OFF), spec("mbpo", "mbpo_r08"),
             spec("mopac", "mpr_k1"), spec("mopac", "mpr_t01")]
    lines = [s.line for s in specs]
    assert study.plot_panels(specs, lines) == [
        ["mopac", "sac", "mpr_off", "mbpo_r08"], ["mopac", "mpr_off", "mpr_k1", "mpr_t01"]]
    assert study.plot_panels(specs[:4], lines[:4]) == [["mopac", "sac", "mpr_off", "mbpo_r08"]]
    # an ablation without results yet: one panel
    assert study.plot_panels(specs, lines[:4]) == [["mopac", "sac", "mpr_off", "mbpo_r08"]]
    assert study.plot_panels(specs, ["mpr_k1"]) == [["mpr_k1"]]


def test_mopac_is_compared_with_each_line_over_seeds_and_paired_by_seed(tmp_path):
    specs = study.plan(["valve"], ["mopac", "sac"], [0, 1, 2], 250, tmp_path)
    for algo, finals in (("mopac", (5.0, 6.0, 7.0)), ("sac", (4.0, 6.0, 5.0))):
        for seed, final in enumerate(finals):
            _fake_run(tmp_path / f"valve/{algo}/seed{seed}", [final], [10], final)
    rows = study.summarize(specs)
    assert [r["seed_ids"] for r in rows] == ["0 1 2", "0 1 2"]
    # differences 1, 0, 2: mean 1, std 1, t(2) = 4.303; Welch: both std 1, 4 dof, t = 2.776
    half = 4.303 / math.sqrt(3)
    [line] = study._target_lines(rows)
    assert f"difference 1.000 [{1 - 2.776 * math.sqrt(2 / 3):.3f}" in line
    assert f"paired by seed: [{1 - half:.3f}, {1 + half:.3f}]" in line
    _fake_run(tmp_path / "valve/sac/seed3", [5.0], [10], 5.0)  # other seeds: no pairing
    [line] = study._target_lines(study.summarize(study.plan(
        ["valve"], ["mopac", "sac"], [0, 1, 2, 3], 250, tmp_path)))
    assert "Welch" in line and "paired" not in line


@pytest.mark.parametrize(("off_finals", "verdict"), [
    ((4.0, 4.1, 3.9), "MPR helps**: +2.000 ["),  # MoPAC 6.0, 6.1, 5.9
    ((4.0, 5.0, 9.0), "MPR has no measurable effect in these seeds**: +0.000 ["),
    ((9.0, 9.1, 8.9), "MPR hurts**: -3.000 ["),
])
def test_the_summary_says_per_task_whether_mpr_helps(tmp_path, off_finals, verdict):
    specs = study.plan(["valve"], ["mopac"], [0, 1, 2], 250, tmp_path,
                       arms=[study.parse_arm("mpr_off=mopac,mpr.enabled=False")])
    for line, finals in (("mopac", (6.0, 6.1, 5.9)), ("mpr_off", off_finals)):
        for seed, final in enumerate(finals):
            _fake_run(tmp_path / f"valve/{line}/seed{seed}", [final], [10], final)
    rows = study.summarize(specs)
    first, *_ = study._target_lines(rows)
    assert first.startswith(f"- **valve: {verdict}")
    rows[1]["env_steps"] = 125  # a line still running is not compared with a finished one
    assert study._target_lines(rows) == [
        "- valve: MoPAC (250 steps) and mpr_off (125 steps) are not compared until both have "
        "run as far"]
    assert "MoPAC 6.0 against MPR off" in first
    assert first.endswith("3 and 3 seeds (final policies over 30 episodes, 95 % Welch interval)")


def test_lines_are_compared_on_the_mean_evaluation_over_a_window_of_steps(tmp_path):
    """Evaluations at 250..1000 steps; the window 500..1000 averages the last three of each run
    (a curve that has not reached the window's end has no value)."""
    specs = study.plan(["valve"], ["mopac", "sac"], [0, 1], 1000, tmp_path)
    for algo, curves in (("mopac", ([0, 3, 4, 5], [9, 5, 6, 7])), ("sac", ([0, 1, 2, 3],
                                                                          [9, 2, 2, 2]))):
        for seed, returns in enumerate(curves):
            _fake_run(tmp_path / f"valve/{algo}/seed{seed}", returns, [1] * 4, 1.0)
    rows = study.summarize(specs, windows={"valve": (500, 1000)})
    mopac, sac = rows
    assert mopac["window"] == "500-1000" and mopac["window_per_seed"] == "4.000 6.000"
    assert mopac["window_return"] == 5.0 and sac["window_return"] == 2.0
    assert mopac["window_ci95_high"] == pytest.approx(5.0 + 12.706, abs=1e-3)  # std sqrt 2
    [line] = study._target_lines(rows)
    # differences 4 - 2 = 2 and 6 - 2 = 4: paired mean 3, std sqrt 2, t(1) = 12.706
    assert "evaluations over 500-1000 steps: 5.0 vs 2.0, difference 3.000" in line
    assert f"paired by seed: [{3 - 12.706:.3f}, {3 + 12.706:.3f}]" in line.split("steps: ")[1]
    _, md = study.write_summary(rows, tmp_path)
    assert "| 500-1000: 5.0 [-7.706, 17.706] |" in md.read_text()
    sac["algo"] = "mpr_off"  # the same rows as MoPAC against MPR off: said on both measures
    assert "; over the evaluations at 500-1000 steps it has no measurable effect in these " \
        "seeds: +3.000 [" in study._target_lines(rows)[0]
    assert study.window_mean(np.array([250, 500]), np.array([1.0, 2.0]), (250, 500)) == 1.5
    assert math.isnan(study.window_mean(np.array([250, 500]), np.array([1.0, 2.0]), (250, 750)))
    assert study.summarize(specs)[0]["window"] == ""  # no window asked: no column
    assert "eval return, mean over a window" not in study.write_summary(
        study.summarize(specs), tmp_path)[1].read_text()
    with pytest.raises(SystemExit, match="--window expects TASK=VALUE"):
        study.main(["tasks", "--window", "valve=1000:500", "--summary-only",
                    "--out", str(tmp_path)])


def test_tasks_and_random_baseline():
    assert study.task_spec("knob").env == "OpenHandKnob-v0"
    assert study.task_spec("Hopper-v5", {"Hopper-v5": 3000}).threshold == 3000
    with pytest.raises(ValueError, match="unknown task"):
        study.task_spec("door")
    with pytest.raises(ValueError, match="unknown algo"):
        study.plan(["valve"], ["ppo"], [0], 100, "runs")
    budgets = study.plan(["valve", "gaiting"], ["sac"], [0], {"valve": 50, "gaiting": 90}, "r")
    assert [s.steps for s in budgets] == [50, 90]
    with pytest.raises(ValueError, match="no --steps budget for gaiting"):
        study.plan(["valve", "gaiting"], ["sac"], [0], {"valve": 50}, "runs")
    specs = study.plan(["valve"], ["mbpo", "mopac"], [0], 100, "runs",
                       ["mbpo:rollout_start_states=100000", "rollout_start_states=2000"])
    assert [study.agent_config(s).rollout_start_states for s in specs] == [100000, 2000]
    with pytest.raises(KeyError):
        study.agent_config(study.plan(["valve"], ["sac"], [0], 100, "runs", ["horizon=3"])[0])
    returns = study.random_returns("InvertedPendulum-v5", 3)
    assert returns.shape == (3,) and (returns >= 1).all() and (returns < 100).all()


def test_arms_get_their_own_folders_settings_and_lines(tmp_path):
    """An arm is one algorithm with settings changed: its own folder and summary line, the
    study's settings first and the arm's last."""
    arms = [study.parse_arm("mpr_off=mopac,mpr.enabled=False"),
            study.parse_arm("mbpo_r08=mbpo,real_ratio=0.8")]
    specs = study.plan(["valve"], ["mopac"], [0], 500, tmp_path, ["updates_per_step=3"],
                       arms=arms)
    assert [s.line for s in specs] == ["mopac", "mpr_off", "mbpo_r08"]
    assert specs[1].folder == str(tmp_path / "valve" / "mpr_off" / "seed0")
    off, mbpo = study.agent_config(specs[1]), study.agent_config(specs[2])
    assert not off.mpr.enabled and off.updates_per_step == 3 and off.real_ratio == 0.8
    assert study.agent_config(specs[0]).mpr.enabled
    assert mbpo.real_ratio == 0.8 and mbpo.algo == "mbpo"
    with pytest.raises(ValueError, match="NAME=ALGO"):
        study.parse_arm("broken=ppo")
    with pytest.raises(ValueError, match="share a name"):
        study.plan(["valve"], ["mopac"], [0], 500, tmp_path, arms=[study.Arm("mopac", "mbpo")])


def test_seeds_are_a_count_or_a_range():
    assert study.seeds("3") == range(3) and study.seeds("3:5") == range(3, 5)
    for bad in ("0", "4:4", "5:3", "-1:2", "x"):
        with pytest.raises(argparse.ArgumentTypeError, match="give N > 0 or A:B"):
            study.seeds(bad)


def test_difference_interval_is_welchs():
    diff, half = study.diff_ci95([3.0, 4.0, 2.0], [1.0, 1.0, 1.0])
    assert diff == pytest.approx(2.0)
    assert half == pytest.approx(4.303 * math.sqrt(1.0 / 3), rel=1e-3)  # dof 2
