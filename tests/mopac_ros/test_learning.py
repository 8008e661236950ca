"""The ROS-free learner core: validation, episode bookkeeping, acting while training, resume."""

import threading

import numpy as np
import pytest

from mopac_core.envs import make_env
from mopac_ros.learning import Learner, LearnerConfig

TASK = "InvertedPendulum-v5"


def _learner(tmp_path, algo="sac", **kw) -> Learner:
    cfg = LearnerConfig(algo=algo, task=TASK, run_dir=str(tmp_path / "run"),
                        overrides=["random_steps=50", "epoch_length=50", "model_train_freq=50",
                                   "rollout_start_states=64", "model.max_epochs=2",
                                   "mpr.num_samples=4"], **kw)
    return Learner(cfg, quiet=True)


def _feed(learner: Learner, steps: int, seed: int = 0, evaluation: bool = False,
          episode0: int = 0) -> None:
    env = make_env(TASK)
    obs, _ = env.reset(seed=seed)
    episode = episode0
    for step in range(steps):
        act = learner.act(obs, deterministic=evaluation)
        nxt, rew, term, trunc, _ = env.step(act)
        assert learner.observe({"obs": obs, "action": act, "reward": rew, "next_obs": nxt,
                                "terminated": float(term), "truncated": float(trunc),
                                "step": step, "episode": episode,
                                "evaluation": float(evaluation), "valid": 1.0})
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
    learner.train()  # inside the warm-up: moves the transition into D_env, no updates
    assert learner.agent.env_steps == 1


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
def test_acting_and_observing_work_while_training_runs_in_another_thread(tmp_path, algo):
    learner = _learner(tmp_path, algo=algo)
    _feed(learner, 60)
    learner.train()  # end of the warm-up: the policy (or planner) acts from now on
    _feed(learner, 60, seed=1, episode0=10)
    trainer = threading.Thread(target=learner.train)
    trainer.start()
    actions = [learner.act(np.zeros(4, np.float32)) for _ in range(20)]
    trainer.join()
    assert learner.pending == 0
    assert all(a.shape == (1,) and np.all(np.abs(a) <= 1) for a in actions)
    with learner._lock:  # as if a long training call were running: nothing waits for it
        done = threading.Event()

        def act_and_observe():
            learner.act(np.zeros(4, np.float32))
            _feed(learner, 5, seed=2, episode0=20)
            done.set()
        threading.Thread(target=act_and_observe).start()
        assert done.wait(60), "act/observe blocked while training held the agent"
    assert learner.pending == 5


def test_resume_continues_with_identical_state(tmp_path):
    learner = _learner(tmp_path, algo="mopac")
    _feed(learner, 60)
    learner.train()
    _feed(learner, 7, seed=3, episode0=50)
    learner.save()
    resumed = Learner.resume(tmp_path / "run", quiet=True)
    assert resumed.agent.env_steps == learner.agent.env_steps
    obs = np.linspace(-0.1, 0.1, 4).astype(np.float32)
    np.testing.assert_array_equal(resumed.act(obs, True), learner.act(obs, True))
    moved = Learner.resume(tmp_path / "run", quiet=True, run_dir=str(tmp_path / "next"))
    assert moved.run_dir == tmp_path / "next" and moved.agent.env_steps == 67
