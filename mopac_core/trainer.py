"""Training loop on a Gymnasium task: act, observe, train; evaluate, log and checkpoint once
per epoch; resume from a run folder exactly where it stopped."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from mopac_core.agents import Agent, make_agent
from mopac_core.checkpoint import Fields, Part, Parts, to_numpy, to_tensors
from mopac_core.config import AgentConfig, apply_override, from_dict, preset, to_dict
from mopac_core.device import select_device
from mopac_core.envs import env_state, make_env, restore_env_state
from mopac_core.logger import progress_line
from mopac_core.run_folder import RunFolder, require_same
from mopac_core.termination import termination_fn


@dataclass
class TrainConfig:
    env: str = "InvertedPendulum-v5"
    """Gymnasium id"""
    algo: str = "mopac"
    """mopac, mbpo, sac or mbrl"""
    steps: int = 5000
    """env steps to train for (in total, counting earlier segments of a resumed run)"""
    seed: int = 0
    """seed of the agent, the env and the evaluation env"""
    out: str = "runs/run"
    """run folder: progress.csv, config.json, checkpoint.pt"""
    eval_episodes: int = 5
    """deterministic evaluation episodes at the end of every epoch"""
    threads: int = 1
    """torch intra-op threads (one is fastest for these small networks on few cores)"""
    device: str = "cpu"
    """torch device of training: cpu, cuda or cuda:N (mopac_core.device)"""
    snapshot_every: int = 0
    """env steps between kept copies of the checkpoint, RUN/checkpoint_STEPS.pt (a multiple of
    the epoch length: the checkpoints of the epochs that end there); 0 = only the latest"""


class Trainer:
    """Owns the envs, the agent and the run folder."""

    KIND = "trainer"

    def __init__(self, cfg: TrainConfig, agent_cfg: AgentConfig | None = None,
                 quiet: bool = False):
        self.cfg, self.quiet = cfg, quiet
        torch.set_num_threads(cfg.threads)
        select_device(cfg.device)
        self.agent_cfg = agent_cfg or preset(cfg.env, cfg.algo)
        every, epoch = cfg.snapshot_every, self.agent_cfg.epoch_length
        if every < 0 or every % epoch:
            raise ValueError(f"snapshot_every {every}: a checkpoint is saved every epoch of "
                             f"{epoch} env steps, so snapshots need a multiple of {epoch} (or 0)")
        self.out = Path(cfg.out)
        self.env, self.eval_env = make_env(cfg.env), make_env(cfg.env)
        obs_dim = self.env.observation_space.shape[0]
        act_dim = self.env.action_space.shape[0]
        self.agent: Agent = make_agent(obs_dim, act_dim, self.agent_cfg, termination_fn(cfg.env),
                                       cfg.seed)
        self.obs, _ = self.env.reset(seed=cfg.seed)
        self.eval_env.reset(seed=cfg.seed + 10_000)
        self.episode_return, self.episode_returns, self.episodes = 0.0, [], 0
        self.metrics: dict[str, float] = {}
        self.folder = RunFolder(self.out, self.KIND, lambda: {
            "train": dataclasses.asdict(self.cfg), "agent": to_dict(self.agent_cfg)}, Parts(
                agent=self.agent.parts(), envs=Part(self._env_state, self._restore_env_state),
                episodes=Fields(self, "episode_return", "episode_returns", "episodes",
                                "metrics")))

    # -- loop -------------------------------------------------------------------------------
    def run(self) -> dict[str, float]:
        """Train until cfg.steps env steps; return the last logged row. The run folder is
        locked meanwhile: RunFolderBusy if another process trains in it."""
        self.folder.start()
        row: dict[str, float] = {}
        try:
            while self.agent.env_steps < self.cfg.steps:
                self._env_step()
                self.metrics.update(self.agent.train())
                steps = self.agent.env_steps
                if steps % self.agent_cfg.epoch_length == 0 or steps == self.cfg.steps:
                    row = self._end_epoch()
        finally:
            self.folder.release()
        return row

    def _env_step(self) -> None:
        action = self.agent.act(self.obs)
        next_obs, reward, terminated, truncated, _ = self.env.step(action)
        self.agent.observe(self.obs, action, reward, next_obs, terminated)
        self.episode_return += float(reward)
        self.obs = next_obs
        if terminated or truncated:
            self.episode_returns.append(self.episode_return)
            self.episodes += 1
            self.episode_return = 0.0
            self.obs, _ = self.env.reset()
            self.agent.reset()

    def evaluate(self, episodes: int) -> list[float]:
        """Returns of `episodes` episodes with the deterministic policy (or the planner)."""
        returns = []
        for _ in range(episodes):
            obs, _ = self.eval_env.reset()
            self.agent.reset()
            done, total = False, 0.0
            while not done:
                obs, reward, terminated, truncated, _ = self.eval_env.step(
                    self.agent.act(obs, deterministic=True))
                total += float(reward)
                done = terminated or truncated
            returns.append(total)
        self.agent.reset()
        return returns

    def _end_epoch(self) -> dict[str, float]:
        returns = self.evaluate(self.cfg.eval_episodes)
        row = self.folder.log({
            **self.metrics, "env_steps": self.agent.env_steps,
            "epoch": self.agent.env_steps // self.agent_cfg.epoch_length,
            "eval/return": float(np.mean(returns)), "eval/return_std": float(np.std(returns)),
            "train/return": float(np.mean(self.episode_returns[-10:]))
            if self.episode_returns else float("nan"),
            "train/episodes": self.episodes, **self.agent.buffer_sizes()})
        if not self.quiet:
            progress_line(row, self.cfg.steps)
        self.folder.save()
        steps = self.agent.env_steps
        if self.cfg.snapshot_every and steps % self.cfg.snapshot_every == 0:
            self.folder.snapshot(steps)
        return row

    # -- checkpoints ------------------------------------------------------------------------
    def _env_state(self) -> dict[str, Any]:
        """The training env mid-episode with its last observation; the evaluation env's RNG
        (its episodes start from a reset)."""
        return to_tensors({"obs": self.obs, "env": env_state(self.env),
                           "eval_rng": self.eval_env.unwrapped.np_random.bit_generator.state})

    def _restore_env_state(self, state: dict[str, Any]) -> None:
        state = to_numpy(state)
        self.obs = state["obs"]
        restore_env_state(self.env, state["env"])
        self.eval_env.unwrapped.np_random.bit_generator.state = state["eval_rng"]

    @classmethod
    def resume(cls, run_dir: str | Path, steps: int | None = None, quiet: bool = False,
               settings: Mapping[str, Any] | None = None, overrides: Sequence[str] = (),
               keep_settings: bool = False) -> Trainer:
        """A trainer continuing the run in `run_dir` (optionally to a new total of `steps`).

        `settings` (TrainConfig fields but steps and out) and `overrides` (`key=value` agent
        settings) are what the caller asked for: `threads`, `device` and `snapshot_every` are
        taken, any other that differs from the checkpoint's raises CheckpointError naming it, unless
        `keep_settings` (the checkpoint's are used). CheckpointError too for a file that is not
        a trainer checkpoint. Nothing in `run_dir` is written before `run` (which refuses if
        another process trains there, or trained there since the checkpoint was read)."""
        bundle = RunFolder.load(run_dir, cls.KIND)
        saved = bundle["config"]
        cfg, agent_cfg = TrainConfig(**saved["train"]), from_dict(saved["agent"])
        asked = dict(settings or {})
        cfg.threads = asked.pop("threads", cfg.threads)  # how to run, not what: may change
        cfg.device = asked.pop("device", cfg.device)
        cfg.snapshot_every = asked.pop("snapshot_every", cfg.snapshot_every)
        if overrides:
            changed = from_dict(saved["agent"])
            for assignment in overrides:
                apply_override(changed, assignment)
            asked["agent"] = to_dict(changed)
        ignored = require_same(run_dir, {**saved["train"], "agent": to_dict(agent_cfg)}, asked,
                               keep_settings, "--keep-checkpoint-settings")
        if ignored and not quiet:
            print(f"keeping the checkpoint's settings: {'; '.join(ignored)}", flush=True)
        cfg.out = str(run_dir)
        if steps is not None:
            cfg.steps = steps
        trainer = cls(cfg, agent_cfg, quiet)
        trainer.folder.restore(bundle, run_dir)
        return trainer


def load_agent(path: str | Path) -> tuple[Agent, str]:
    """(the agent, its Gymnasium id) of the trainer checkpoint at `path`, a run folder or a
    checkpoint file (a snapshot, `checkpoint_STEPS.pt`), to look at: weights, buffers and
    counters as saved, nothing written. CheckpointError for a file that is not a trainer's."""
    bundle = RunFolder.load(path, Trainer.KIND)
    env_id = bundle["config"]["train"]["env"]
    env = make_env(env_id)
    agent = make_agent(env.observation_space.shape[0], env.action_space.shape[0],
                       from_dict(bundle["config"]["agent"]), termination_fn(env_id))
    agent.parts().load_state_dict(bundle["state"]["agent"])
    return agent, env_id
