"""The ROS-free learner core: validation, episode bookkeeping, resume (keeping the log, refusing
other settings and other loops' checkpoints), and the training process: acting and taking
transitions while its child trains, its start-up errors."""

import csv
import dataclasses
import threading
import time

import numpy as np
import pytest

from mopac_core.checkpoint import CheckpointError
from mopac_core.envs import make_env
from mopac_core.plot import load_curve, plot_runs
from mopac_core.trainer import Trainer
from mopac_ros.learner.learning import Learner, LearnerConfig
from mopac_ros.learner.training_process import TrainingProcess, _open_learner
from tests.mopac_core.test_run_folder import holder, stop

TASK = "InvertedPendulum-v5"


TINY = ["random_steps=50", "epoch_length=50", "model_train_freq=50", "rollout_start_states=64",
        "model.max_epochs=2", "mpr.num_samples=4"]


def _config(tmp_path, algo="sac", **kw) -> LearnerConfig:
    return LearnerConfig(**{"algo": algo, "task": TASK, "run_dir": str(tmp_path / "run"),
                            "overrides": TINY, **kw})


def _learner(tmp_path, algo="sac", **kw) -> Learner:
    return Learner(_config(tmp_path, algo, **kw), quiet=True)


def _feed(learner: Learner, steps: int, seed: int = 0, evaluation: bool = False,
          episode0: int = 0, invalid: int = 0) -> None:
    """`steps` transitions of the task, the first `invalid` marked as having had no action; the
    last one ends its episode (as the env node's episode limit does)."""
    env = make_env(TASK)
    obs, _ = env.reset(seed=seed)
    episode = episode0
    for step in range(steps):
        act = learner.agent.act(obs, deterministic=evaluation)
        nxt, rew, term, trunc, _ = env.step(act)
        assert learner.observe({"obs": obs, "action": act, "reward": rew, "next_obs": nxt,
                                "terminated": float(term),
                                "truncated": float(trunc or step == steps - 1),
                                "step": step, "episode": episode,
                                "evaluation": float(evaluation),
                                "valid": float(step >= invalid)})
        obs = nxt
        if term or trunc:
            obs, _ = env.reset()
            episode += 1


@pytest.mark.parametrize("bad", [
    {"obs": np.zeros(3)},
    {"reward": np.array([np.nan])},
    {"action": np.array([2.0])},
    {"next_obs": None},
])
def test_malformed_transitions_are_rejected_and_counted(tmp_path, bad):
    learner = _learner(tmp_path)
    good = {"obs": np.zeros(4), "action": np.zeros(1), "reward": np.zeros(1),
            "next_obs": np.zeros(4), "terminated": np.zeros(1)}
    transition = {k: v for k, v in {**good, **bad}.items() if v is not None}
    assert not learner.observe(transition)
    assert learner.rejected == 1 and learner.pending == 0
    assert learner.observe(good) and learner.pending == 1
    learner.train()  # inside the warm-up: no updates
    assert learner.agent.env_steps == 1 and learner.pending == 0


def test_evaluation_episodes_stay_out_of_the_buffer_and_make_a_log_row(tmp_path):
    learner = _learner(tmp_path, epochs=1)
    _feed(learner, 60)
    learner.train()
    steps = learner.agent.env_steps
    _feed(learner, 30, seed=1, evaluation=True, episode0=100)
    learner.train()
    assert learner.agent.env_steps == steps
    assert not learner.done  # the evaluation block is logged when training resumes or at finish
    learner.finish()
    assert learner.done
    rows = (tmp_path / "run" / "progress.csv").read_text().splitlines()
    assert len(rows) == 2 and rows[1].startswith(str(steps))


@pytest.mark.parametrize("algo", ["mopac", "mbrl"])
def test_the_training_process_acts_and_takes_transitions_while_its_child_trains(tmp_path,
                                                                                  algo):
    process = TrainingProcess(_config(tmp_path, algo), niceness=0, plot=False,
                              log=lambda _: None)
    env = make_env(TASK)
    try:
        for block, steps in enumerate((60, 60)):  # the warm-up, then steps the child trains on
            obs, _ = env.reset(seed=block)
            actions = []
            for step in range(steps):
                actions.append(process.act(obs))
                nxt, rew, term, trunc, _ = env.step(actions[-1])
                process.observe({"obs": obs, "action": actions[-1], "reward": rew,
                                 "next_obs": nxt, "terminated": float(term),
                                 "truncated": float(trunc), "step": step, "episode": block})
                obs = env.reset()[0] if term or trunc else nxt
            assert all(a.shape == (1,) and np.all(np.abs(a) <= 1) for a in actions)
            deadline = time.monotonic() + 300
            while (process.status["env_steps"], process.status["pending_steps"]) != (
                    60 * (block + 1), 0):
                assert time.monotonic() < deadline, process.status
                time.sleep(0.05)
        assert not process.status["warming_up"] and "model/holdout_mse" in process.status
        with pytest.raises(ValueError, match="4 finite values"):
            process.act(np.full(4, np.nan))
    finally:
        process.stop()
    assert (tmp_path / "run" / "checkpoint.pt").exists()
    # a transition arriving during shutdown, after the child stopped: counted, not raised
    process.observe({"obs": obs, "action": actions[-1], "reward": 0.0, "next_obs": obs,
                     "terminated": 0.0, "truncated": 0.0, "step": 0, "episode": 9})
    assert process.late_transitions == 1


def test_resume_continues_with_identical_state(tmp_path):
    learner = _learner(tmp_path, algo="mopac")
    _feed(learner, 60)
    learner.train()
    _feed(learner, 7, seed=3, episode0=50)
    learner.save()
    resumed = Learner.resume(tmp_path / "run", quiet=True)
    assert resumed.agent.env_steps == learner.agent.env_steps
    obs = np.linspace(-0.1, 0.1, 4).astype(np.float32)
    np.testing.assert_array_equal(resumed.agent.act(obs, True), learner.agent.act(obs, True))
    moved = Learner.resume(tmp_path / "run", quiet=True, run_dir=str(tmp_path / "next"))
    assert moved.run_dir == tmp_path / "next" and moved.agent.env_steps == 67


def _rows(run) -> list[dict]:
    with (run / "progress.csv").open() as f:
        return list(csv.DictReader(f))


def _epoch(learner: Learner, index: int, invalid: int = 0) -> None:
    """One epoch as the env node sends it: 50 training steps (the first `invalid` without an
    action), then an evaluation block, logged when the next training step or `finish` comes."""
    _feed(learner, 50, seed=index, episode0=100 * index, invalid=invalid)
    learner.train()
    _feed(learner, 30, seed=1000 + index, evaluation=True, episode0=100 * index + 50)


def test_the_epoch_logged_counts_evaluations_when_steps_had_no_action(tmp_path):
    learner = _learner(tmp_path)
    for index, invalid in enumerate((0, 4, 4)):
        _epoch(learner, index, invalid)
    learner.finish()
    rows = _rows(tmp_path / "run")
    assert [int(r["env_steps"]) for r in rows] == [50, 96, 142]  # 96 // 50 = 1 again
    assert [int(r["epoch"]) for r in rows] == [1, 2, 3]


def test_three_resumes_keep_every_row_of_the_log_and_the_curve(tmp_path):
    run = tmp_path / "run"
    cfg = _config(tmp_path)
    learner = Learner(cfg, quiet=True)
    _epoch(learner, 0)
    learner.finish()  # stopped: epoch 1 logged, saved
    for index in (1, 2):  # restarted twice, one epoch each
        learner = Learner.resume(run, quiet=True, requested=cfg)
        _epoch(learner, index)
        learner.finish()
    assert [int(r["epoch"]) for r in _rows(run)] == [1, 2, 3]
    learner = Learner.resume(run, quiet=True, requested=cfg)
    _epoch(learner, 3)
    learner.save()
    _feed(learner, 1, seed=9, episode0=900)  # epoch 4's row is logged, then the learner is
    # killed before saving
    assert [int(r["epoch"]) for r in _rows(run)] == [1, 2, 3, 4]
    learner = Learner.resume(run, quiet=True, requested=cfg)  # third resume
    learner.finish()  # logs epoch 4 again from the checkpoint's evaluation returns
    rows = _rows(run)
    assert [int(r["epoch"]) for r in rows] == [1, 2, 3, 4], "the killed run's row is replaced"
    assert [int(r["env_steps"]) for r in rows] == [50, 100, 150, 200]
    steps, _returns = load_curve(run)
    assert list(steps) == [50, 100, 150, 200]  # what the learning curve plots
    assert plot_runs([run], run / "learning_curve.png").stat().st_size > 0


def test_a_resume_with_other_settings_is_refused_unless_asked(tmp_path):
    learner = _learner(tmp_path)
    _feed(learner, 60)
    learner.train()
    learner.save()
    other = _config(tmp_path, algo="mbpo", task="InvertedDoublePendulum-v5", seed=4,
                    overrides=[*TINY, "mpr.num_samples=8", "model.max_epochs=2.0"])
    with pytest.raises(CheckpointError) as refused:
        Learner.resume(tmp_path / "run", quiet=True, requested=other)
    message = str(refused.value)
    for difference in ("algo: checkpoint 'sac', requested 'mbpo'",
                       "task: checkpoint 'InvertedPendulum-v5', requested "
                       "'InvertedDoublePendulum-v5'", "seed: checkpoint 0, requested 4",
                       "agent.mpr.num_samples: checkpoint 4, requested 8"):
        assert difference in message
    assert "max_epochs" not in message and "keep_checkpoint_settings:=true" in message
    # how to run may change: a new epochs target, threads
    same = Learner.resume(tmp_path / "run", quiet=True,
                          requested=_config(tmp_path, epochs=7, threads=2))
    assert (same.cfg.epochs, same.cfg.threads, same.agent.env_steps) == (7, 2, 60)
    kept = Learner.resume(tmp_path / "run", quiet=True, requested=dataclasses.replace(
        other, keep_checkpoint_settings=True))
    assert (kept.cfg.algo, kept.cfg.task, kept.agent_cfg.mpr.num_samples) == (
        "sac", TASK, 4)
    assert kept.agent.env_steps == 60


def test_a_checkpoint_of_the_other_loop_is_refused(tmp_path):
    _learner(tmp_path).save()
    with pytest.raises(CheckpointError) as refused:
        Trainer.resume(tmp_path / "run")
    assert str(refused.value) == f"{tmp_path / 'run'}: a learner checkpoint, not a trainer one"


def test_the_training_process_reports_a_bad_checkpoint_in_one_message(tmp_path):
    learner = _learner(tmp_path)
    _feed(learner, 10)
    learner.finish()  # saved, and the run folder let go for the training process
    path = tmp_path / "run" / "checkpoint.pt"
    path.write_bytes(path.read_bytes()[:100])
    logged: list[str] = []
    with pytest.raises(ValueError) as failed:
        TrainingProcess(_config(tmp_path), niceness=0, plot=False, log=logged.append)
    assert str(failed.value).startswith(f"{path}: truncated or corrupt checkpoint")
    assert not logged


def test_a_new_training_process_waits_for_the_lock_of_one_still_saving_its_run(tmp_path):
    """The training process of a learner node that was just killed may still be writing its
    last checkpoint: the next one reads the run folder only once that process has let it go."""
    _learner(tmp_path).finish()
    other = holder(tmp_path / "run")  # (as the old training process would, saving)
    opened: list = []
    opening = threading.Thread(target=lambda: opened.append(_open_learner(_config(tmp_path),
                                                                          "")))
    try:
        opening.start()
        opening.join(timeout=2.0)
        assert opening.is_alive() and not opened  # waiting, the checkpoint not read
    finally:
        stop(other)
    opening.join(timeout=60)
    assert opened and opened[0][1].startswith(f"resumed from {tmp_path / 'run'}")
