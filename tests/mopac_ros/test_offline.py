"""Offline training from MCAP runs (the real entry point) and replay over real DDS."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import time

import numpy as np
import pytest
import torch

from mopac_ros import segments
from mopac_ros.learner.learning import Learner, LearnerConfig
from mopac_ros.offline import LoadStats, main, read_transitions, train_offline
from mopac_ros.recorder.mcap_reader import RunReader
from mopac_ros.recorder.mcap_writer import McapLogError
from tests.mopac_ros.synthetic_runs import ACT_DIM, DT_NS, OBS_DIM, write_synthetic_run
from tests.ros_helpers import NodeProcess, RosProbe, wait_until

TINY = ["random_steps=100", "updates_per_step=1", "epoch_length=100", "model_train_freq=50",
        "rollout_start_states=32", "sac.hidden=(32, 32)", "sac.batch_size=32",
        "model.hidden=32", "model.max_epochs=2", "model.batch_size=64", "mpr.num_samples=4"]


def test_train_command_leaves_a_checkpoint_the_learner_resumes(tmp_path):
    runs = [tmp_path / "run_a", tmp_path / "run_b"]
    write_synthetic_run(runs[0], 150, seed=0, nan_at=(10,), invalid_at=(20,))
    write_synthetic_run(runs[1], 150, seed=1)
    out = tmp_path / "offline"
    cmd = [sys.executable, "-m", "mopac_ros.offline", "train", *map(str, runs), "--algo",
           "mopac", "--out", str(out), "--epochs", "1"]
    for setting in TINY:
        cmd += ["--set", setting]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=600,
                          env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert done.returncode == 0, done.stderr
    assert "299 transitions from 2 run(s) (1 malformed, 0 rejected)" in done.stdout

    learner = Learner.resume(out, quiet=True)
    agent = learner.agent
    assert (learner.cfg.algo, learner.cfg.obs_dim, learner.cfg.act_dim) == ("mopac", OBS_DIM,
                                                                             ACT_DIM)
    assert agent.env_steps == 298, "the NaN one dropped, the one marked invalid not learned"
    assert len(agent.env_buffer) == 298
    # online schedule: G=1 update per step after the 100 random steps, plus one extra epoch
    assert agent.updates == (298 - 100) + 100
    assert len(agent.model_buffer) > 0, "model predictive rollouts filled D_model"


def test_offline_training_follows_the_online_schedule(tmp_path):
    run = tmp_path / "run"
    write_synthetic_run(run, 260)
    cfg = LearnerConfig(algo="sac", run_dir=str(tmp_path / "sac"), overrides=TINY)
    result = train_offline([run], cfg, epochs=2)
    assert (result.observed, result.rejected, result.stats.malformed) == (260, 0, [])
    assert result.learner.agent.updates == (260 - 100) + 2 * 100
    assert result.checkpoint == tmp_path / "sac"
    resumed = Learner.resume(result.checkpoint, quiet=True)
    obs = np.zeros(OBS_DIM)
    np.testing.assert_array_equal(resumed.agent.act(obs, deterministic=True),
                                  result.learner.agent.act(obs, deterministic=True))

    with pytest.raises(McapLogError, match="already has a checkpoint"):
        train_offline([run], LearnerConfig(algo="sac", run_dir=str(tmp_path / "sac"),
                                           overrides=TINY))
    more = train_offline([run], LearnerConfig(run_dir=str(tmp_path / "sac")), resume=True)
    assert more.learner.agent.env_steps == 520, "resume adds the run's transitions again"


def test_offline_progress_lines_show_what_offline_training_did(tmp_path, capsys):
    run = tmp_path / "run"
    write_synthetic_run(run, 260, evaluation_episodes=(2,))  # steps 100-149 evaluate
    cfg = LearnerConfig(algo="sac", run_dir=str(tmp_path / "sac"), overrides=TINY)
    result = train_offline([run], cfg, epochs=1, quiet=False)
    lines = capsys.readouterr().out.splitlines()
    # after 100 and 200 transitions (epoch_length), at the end of the run, after the extra epoch
    assert len(lines) == 4, lines
    figures = [re.search(r"\| steps (\d+) \| updates (\d+) \|", line) for line in lines]
    assert [(int(f[1]), int(f[2])) for f in figures] == [(100, 0), (150, 50), (210, 110),
                                                         (210, 210)]
    assert result.learner.agent.updates == 210
    assert all("eval" not in line for line in lines), "the recorded evaluations are not its own"
    assert all(" q " in line for line in lines[1:])
    with (tmp_path / "sac" / "progress.csv").open() as f:
        assert len(f.readlines()) == 2, "the recorded evaluation still makes its log row"


def test_train_resume_refuses_other_settings_unless_asked(tmp_path, capsys):
    run, out = tmp_path / "run", tmp_path / "sac"
    write_synthetic_run(run, 120)
    train_offline([run], LearnerConfig(algo="sac", run_dir=str(out), overrides=TINY))
    resume = ["train", str(run), "--out", str(out), "--resume"]

    assert main([*resume, "--algo", "mopac", "--set", "sac.batch_size=64", "--seed", "0"]) == 2
    error = capsys.readouterr().err
    assert "algo: checkpoint 'sac', requested 'mopac'" in error
    assert "agent.sac.batch_size: checkpoint 32, requested 64" in error
    assert "seed" not in error.split("settings than requested")[1], "seed 0 is the checkpoint's"
    assert Learner.resume(out, quiet=True).agent.env_steps == 120, "nothing trained"

    assert main([*resume, "--algo", "sac", "--set", "sac.batch_size=32"]) == 0, "the same"
    assert main([*resume, "--algo", "mopac", "--keep-checkpoint-settings"]) == 0
    kept = Learner.resume(out, quiet=True)
    assert (kept.cfg.algo, kept.agent_cfg.sac.batch_size, kept.agent.env_steps) == ("sac", 32,
                                                                                    360)
    with pytest.raises(SystemExit):
        main(["train", str(run), "--out", str(tmp_path / "new"), "--keep-checkpoint-settings"])


def test_read_transitions_reports_malformed_messages(tmp_path):
    run = tmp_path / "run"
    write_synthetic_run(run, 40, nan_at=(3, 7))
    stats = LoadStats()
    steps = [int(t["step"][0]) for t in read_transitions([run], stats)]
    assert steps == [s for s in range(40) if s not in (3, 7)]
    assert (stats.runs, stats.messages, len(stats.malformed)) == (1, 40, 2)
    assert "non-finite" in stats.malformed[0]


def test_train_command_errors_clearly(tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    done = subprocess.run([sys.executable, "-m", "mopac_ros.offline", "train", str(empty),
                           "--out", str(tmp_path / "x")], capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 2
    assert "no .mcap files" in done.stderr
    if not torch.cuda.is_available():  # a device torch here cannot use: refused, not CPU
        run = tmp_path / "run"
        write_synthetic_run(run, 30)
        done = subprocess.run([sys.executable, "-m", "mopac_ros.offline", "train", str(run),
                               "--out", str(tmp_path / "y"), "--device", "cuda"],
                              capture_output=True, text=True, timeout=300)
        assert done.returncode == 2 and "device 'cuda': this torch" in done.stderr, done.stderr
        assert not (tmp_path / "y" / "checkpoint.pt").exists()


def test_replay_republishes_with_original_timing(ros_domain_id, tmp_path):
    from std_msgs.msg import Float64MultiArray

    run = tmp_path / "run"
    n = write_synthetic_run(run, 30)
    recorded = [segments.from_msg(m) for _, m in RunReader(run).decoded()]
    rate = 2.0
    with RosProbe(ros_domain_id) as probe:
        received = []
        probe.node.create_subscription(
            Float64MultiArray, "/mopac/transition",
            lambda msg: received.append((time.monotonic(), segments.from_msg(msg))), 100)
        with NodeProcess("mopac_ros.offline", ros_domain_id, args=[
                "replay", str(run), "--rate", str(rate), "--wait-for-subscribers", "60"]) as play:
            wait_until(lambda: len(received) >= n, 90, what=f"{n} replayed transitions")
            assert play.proc.wait(60) == 0, play.output()
    assert len(received) == n
    for (_, got), want in zip(received, recorded):
        for name in segments.TRANSITION:
            np.testing.assert_array_equal(got[name], want[name])
    paced = (n - 1) * DT_NS * 1e-9 / rate
    # the replay's own clock: sleeping to each message's time can only make it later, never early
    # (the log gives it to the millisecond)
    published = float(play.output().split(f"replayed {n} messages of 1 topics in ")[1].split()[0])
    assert paced - 1e-3 <= published < paced + 30.0, play.output()
    # and the pacing shows on the wire (loosely: a loaded machine may deliver a burst late)
    span = received[-1][0] - received[0][0]
    assert span >= 0.5 * paced, ("not paced on the wire", span, paced)
