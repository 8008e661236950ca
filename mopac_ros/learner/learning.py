"""The learner without ROS: a mopac_core agent fed with `/mopac/transition` segments, episode
bookkeeping, CSV log and checkpoints in a run folder (`mopac_core.run_folder`).

The learner node runs it in its training process (`training_process`); offline training
(`mopac_ros.offline`) feeds it transitions read back from MCAP. Both leave the same checkpoint,
so either can resume the other. One thread drives it: acting while it trains is the training
process's.
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from mopac_core.agents import Agent, make_agent
from mopac_core.checkpoint import FILENAME, Fields, Parts
from mopac_core.config import AgentConfig, apply_override, from_dict, preset, to_dict
from mopac_core.device import select_device
from mopac_core.logger import progress_line
from mopac_core.run_folder import RunFolder, require_same
from mopac_core.termination import termination_fn

log = logging.getLogger(__name__)


@dataclass
class LearnerConfig:
    algo: str = "mopac"
    """mopac, mbpo, sac or mbrl"""
    task: str = "OpenHandValve-v0"
    """Gymnasium id of the matching simulated task: picks the preset and, by default, the sizes"""
    obs_dim: int = 0
    """observation size; 0 = from the task's Gymnasium env"""
    act_dim: int = 0
    """action size; 0 = from the task's Gymnasium env"""
    seed: int = 0
    """seed of the agent (network initialisation, sampling)"""
    run_dir: str = "runs/learner"
    """checkpoint.pt, progress.csv, config.json"""
    overrides: list[str] = field(default_factory=list)
    """agent settings as `key=value` (dotted, like `--set` of `python -m mopac_core train`)"""
    learn_from_evaluation: bool = False
    """also add transitions of deterministic evaluation episodes to D_env"""
    epochs: int = 0
    """`done` becomes true after this many logged evaluations; 0 = never"""
    threads: int = 1
    """torch intra-op threads"""
    device: str = "cpu"
    """torch device of training (model fits, MPR, SAC): cpu, cuda or cuda:N; the acting copy
    of the policy stays on the CPU of the learner's host (mopac_core.device)"""
    keep_checkpoint_settings: bool = False
    """on resuming (run_dir or init_from): continue with the checkpoint's task, algo, seed, sizes,
    overrides and learn_from_evaluation where these differ; false: refuse to start"""


RESUME_TAKES = ("run_dir", "epochs", "threads", "device", "keep_checkpoint_settings")
"""LearnerConfig fields a resume takes from the request: how to run, not what is learned"""


def task_dims(task: str) -> tuple[int, int]:
    """(obs_dim, act_dim) of a Gymnasium id."""
    from mopac_core.envs import make_env

    env = make_env(task)
    try:
        return env.observation_space.shape[0], env.action_space.shape[0]
    finally:
        env.close()


class Learner:
    """Agent + run folder."""

    KIND = "learner"

    def __init__(self, cfg: LearnerConfig, agent_cfg: AgentConfig | None = None,
                 quiet: bool = False, resume: tuple[Mapping[str, Any], str | Path] | None = None):
        """A new learner in `cfg.run_dir`, or with `resume` (a checkpoint `RunFolder.load`ed and
        where from) the one checkpointed there: its log continues if that is `cfg.run_dir`."""
        self.cfg, self.quiet = cfg, quiet
        torch.set_num_threads(cfg.threads)
        select_device(cfg.device)
        if agent_cfg is None:
            agent_cfg = preset(cfg.task, cfg.algo)
            for assignment in cfg.overrides:
                apply_override(agent_cfg, assignment)
        self.agent_cfg = agent_cfg
        if not (cfg.obs_dim and cfg.act_dim):
            cfg.obs_dim, cfg.act_dim = task_dims(cfg.task)
        self.agent: Agent = make_agent(cfg.obs_dim, cfg.act_dim, agent_cfg,
                                       termination_fn(cfg.task), cfg.seed)
        if not quiet and hasattr(self.agent, "precision"):
            print(self.agent.precision, flush=True)
        self.run_dir = Path(cfg.run_dir)
        self.metrics: dict[str, float] = {}
        self.rejected = 0
        self.episode: tuple[int, float] | None = None  # (episode id, return so far)
        self.train_returns: list[float] = []
        self.eval_returns: list[float] = []
        self.folder = RunFolder(self.run_dir, self.KIND, lambda: {
            "train": {"env": cfg.task, "algo": cfg.algo, "seed": cfg.seed, "source": "learner"},
            "learner": dataclasses.asdict(cfg), "agent": to_dict(agent_cfg)}, Parts(
                agent=self.agent.parts(), learner=Fields(
                    self, "metrics", "rejected", "episode", "train_returns", "eval_returns")))
        if resume is not None:
            self.folder.restore(*resume)
        self.folder.start()

    @property
    def evaluations(self) -> int:
        """Evaluation blocks logged (one row each)."""
        return self.folder.rows

    # -- learning -----------------------------------------------------------------------------
    def check(self, segments: Mapping[str, np.ndarray]) -> str | None:
        """Why a transition cannot be learned from, or None if it can."""
        sizes = {"obs": self.cfg.obs_dim, "next_obs": self.cfg.obs_dim,
                 "action": self.cfg.act_dim, "reward": 1, "terminated": 1}
        for name, size in sizes.items():
            if name not in segments:
                return f"missing segment {name!r}"
            value = np.asarray(segments[name])
            if value.size != size:
                return f"segment {name!r} has {value.size} values, expected {size}"
            if not np.all(np.isfinite(value)):
                return f"segment {name!r} is not finite"
        if np.any(np.abs(segments["action"]) > 1.0 + 1e-6):
            return "action outside [-1, 1]"
        return None

    def observe(self, segments: Mapping[str, np.ndarray]) -> bool:
        """Take one transition (segments of `mopac_ros.segments.TRANSITION`) into D_env and the
        episode bookkeeping; False if rejected (counted, logged).

        Evaluation transitions count toward evaluation returns and, unless
        `learn_from_evaluation`, stay out of D_env; a transition with `valid` = 0 (the env node
        held the hand because no action came) is only counted in the episode's return. The
        first training transition after an evaluation block logs the block.
        """
        reason = self.check(segments)
        if reason is not None:
            self.rejected += 1
            log.warning("transition rejected: %s", reason)
            return False
        value = {k: np.array(v, np.float64).ravel() for k, v in segments.items()}
        evaluation = bool(value.get("evaluation", [0.0])[0])
        if not evaluation and self.eval_returns and not self.done:
            self._log_evaluation()
        if value.get("valid", [1.0])[0] and (self.cfg.learn_from_evaluation or not evaluation):
            self.agent.observe(value["obs"], value["action"], float(value["reward"][0]),
                               value["next_obs"], bool(value["terminated"][0]))
        self._track_episode(value, evaluation)
        return True

    def _track_episode(self, value: dict[str, np.ndarray], evaluation: bool) -> None:
        episode = int(value.get("episode", [0])[0])
        if self.episode is None or self.episode[0] != episode:
            self.episode = (episode, 0.0)
        self.episode = (episode, self.episode[1] + float(value["reward"][0]))
        if value["terminated"][0] or value.get("truncated", [0.0])[0]:
            (self.eval_returns if evaluation else self.train_returns).append(self.episode[1])
            self.episode = None

    def train(self) -> dict[str, float]:
        """All training due for the transitions observed so far."""
        if self.agent.trained_steps == self.agent.env_steps:
            return {}
        metrics = self.agent.train()
        self.metrics.update(metrics)
        return metrics

    def train_epochs(self, epochs: int) -> dict[str, float]:
        """`epochs` more epochs of training on the data already observed (offline training)."""
        metrics = self.agent.train_epochs(epochs)
        self.metrics.update(metrics)
        return metrics

    @property
    def pending(self) -> int:
        """Transitions observed whose training is not done yet."""
        return self.agent.env_steps - self.agent.trained_steps

    @property
    def done(self) -> bool:
        return bool(self.cfg.epochs) and self.evaluations >= self.cfg.epochs

    def finish(self) -> None:
        """Log a pending evaluation (unless `epochs` are done), checkpoint and give the run
        folder's lock back (call when the run ends)."""
        if self.eval_returns and not self.done:
            self._log_evaluation()
        self.save()
        self.folder.release()

    def _log_evaluation(self) -> None:
        """One CSV row and progress line per block of consecutive evaluation episodes."""
        agent = self.agent
        # the epoch is the env node's (its training episodes, then this evaluation block), not
        # env_steps // epoch_length: steps without an action in time are not learned from
        row = {**self.metrics, "env_steps": agent.env_steps, "epoch": self.evaluations + 1,
               "eval/return": float(np.mean(self.eval_returns)),
               "eval/return_std": float(np.std(self.eval_returns)),
               "train/episodes": len(self.train_returns), **agent.buffer_sizes()}
        if self.train_returns:
            row["train/return"] = float(np.mean(self.train_returns))
        row = self.folder.log(row)
        self.eval_returns, self.train_returns = [], []
        if not self.quiet:
            total = self.cfg.epochs * agent.cfg.epoch_length if self.cfg.epochs else 0
            progress_line(row, total)

    # -- checkpoints --------------------------------------------------------------------------
    def save(self) -> Path:
        return self.folder.save()

    @classmethod
    def resume(cls, source: str | Path, quiet: bool = False,
               requested: LearnerConfig | None = None, asked: Collection[str] | None = None,
               **changes: Any) -> Learner:
        """The learner saved in the run folder `source`, to continue there or in `run_dir`.

        `requested`: the config the caller asked for. Its RESUME_TAKES fields are taken (run_dir:
        an offline-trained learner can continue in a new folder); a setting of what is learned
        that differs from the checkpoint's raises CheckpointError naming it, unless its
        `keep_checkpoint_settings` (the checkpoint's are kept). Which settings: with `asked`
        None, every field (the learner node, whose parameters are its whole config; its
        overrides are the full list); else only the `asked` fields (a command line, as
        `python -m mopac_ros.offline train --resume`: its overrides change the checkpoint's
        agent settings). Checked before anything is restored. `changes` replace config fields as
        they are (e.g. `epochs=`). CheckpointError for a file that is not a learner
        checkpoint."""
        bundle = RunFolder.load(source, cls.KIND)
        saved = bundle["config"]["learner"]
        if requested is not None:
            ignored = _settings_differences(source, saved, requested, asked)
            if ignored:
                log.warning("%s: keeping the checkpoint's settings: %s", source,
                            "; ".join(ignored))
            changes = {**{f: getattr(requested, f) for f in RESUME_TAKES}, **changes}
        cfg = LearnerConfig(**{**saved, "run_dir": str(source), **changes})
        return cls(cfg, from_dict(bundle["config"]["agent"]), quiet, resume=(bundle, source))

    @staticmethod
    def has_checkpoint(run_dir: str | Path) -> bool:
        return (Path(run_dir) / FILENAME).exists()


def _settings_differences(source: str | Path, saved: dict[str, Any], requested: LearnerConfig,
                          asked: Collection[str] | None) -> list[str]:
    """How `requested` differs from the checkpoint's learner config `saved` in what is learned
    (CheckpointError unless `requested.keep_checkpoint_settings`); `asked` as in
    `Learner.resume`. Overrides compare by the settings they make, so `x=4` equals `x=4.0`; a
    size of 0 means the task's and so matches any."""
    def agent(overrides: Sequence[str], base: list[str]) -> dict[str, Any]:
        cfg = preset(saved["task"], saved["algo"])
        for assignment in (*base, *overrides):
            apply_override(cfg, assignment)
        return to_dict(cfg)

    fields = dataclasses.asdict(requested)
    if asked is None:  # the node: every parameter, its overrides the whole list
        compared = {k: v for k, v in fields.items() if k not in (*RESUME_TAKES, "overrides")
                    and not (k.endswith("_dim") and v == 0)}
        wanted = agent(requested.overrides, [])
        how = "-p keep_checkpoint_settings:=true"
    else:  # a command line: what it set, its overrides on top of the checkpoint's
        compared = {k: fields[k] for k in asked if k != "overrides"}
        wanted = agent(requested.overrides if "overrides" in asked else [], saved["overrides"])
        how = "--keep-checkpoint-settings"
    return require_same(source, {**saved, "agent": agent([], saved["overrides"])},
                        {**compared, "agent": wanted}, requested.keep_checkpoint_settings, how)
