"""Training loop on a Gymnasium task: act, observe, train; evaluate, log and checkpoint once
per epoch; resume from a run folder exactly where it stopped."""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from mopac_core import checkpoint
from mopac_core.agents import Agent, make_agent
from mopac_core.config import AgentConfig, apply_override, from_dict, preset, to_dict
from mopac_core.envs import env_state, make_env, restore_env_state
from mopac_core.logger import CSVLogger, progress_line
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


class Trainer:
    """Owns the envs, the agent, the logger and the run folder."""

    def __init__(self, cfg: TrainConfig, agent_cfg: AgentConfig | None = None,
                 quiet: bool = False):
        self.cfg, self.quiet = cfg, quiet
        torch.set_num_threads(cfg.threads)
        self.agent_cfg = agent_cfg or preset(cfg.env, cfg.algo)
        self.out = Path(cfg.out)
        self.out.mkdir(parents=True, exist_ok=True)
        self.env, self.eval_env = make_env(cfg.env), make_env(cfg.env)
        obs_dim = self.env.observation_space.shape[0]
        act_dim = self.env.action_space.shape[0]
        self.agent: Agent = make_agent(obs_dim, act_dim, self.agent_cfg, termination_fn(cfg.env),
                                       cfg.seed)
        self.obs, _ = self.env.reset(seed=cfg.seed)
        self.eval_env.reset(seed=cfg.seed + 10_000)
        self.episode_return, self.episode_returns, self.episodes = 0.0, [], 0
        self.metrics: dict[str, float] = {}
        self.wall_offset, self.started = 0.0, time.monotonic()
        self.logger: CSVLogger | None = None
        self.log_rows = 0  # rows in progress.csv

    # -- loop -------------------------------------------------------------------------------
    def run(self) -> dict[str, float]:
        """Train until cfg.steps env steps; return the last logged row."""
        if self.logger is None:
            self._write_config()
            self.logger = CSVLogger(self.out / "progress.csv")
        row: dict[str, float] = {}
        while self.agent.env_steps < self.cfg.steps:
            self._env_step()
            self.metrics.update(self.agent.train())
            steps = self.agent.env_steps
            if steps % self.agent_cfg.epoch_length == 0 or steps == self.cfg.steps:
                row = self._end_epoch()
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
        wall = self.wall_offset + time.monotonic() - self.started
        row = {**self.metrics, "env_steps": self.agent.env_steps,
               "epoch": self.agent.env_steps // self.agent_cfg.epoch_length,
               "eval/return": float(np.mean(returns)), "eval/return_std": float(np.std(returns)),
               "train/return": float(np.mean(self.episode_returns[-10:]))
               if self.episode_returns else float("nan"),
               "train/episodes": self.episodes, "buffer/env": len(self.agent.env_buffer),
               "time/wall": wall, "time/sps": self.agent.env_steps / max(wall, 1e-9)}
        if hasattr(self.agent, "model_buffer"):
            row["buffer/model"] = len(self.agent.model_buffer)
        self.logger.log(row)
        self.log_rows += 1
        if not self.quiet:
            progress_line(row, self.cfg.steps)
        self.save()
        return row

    # -- checkpoints ------------------------------------------------------------------------
    def save(self) -> Path:
        wall = self.wall_offset + time.monotonic() - self.started
        return checkpoint.save(self.out, {
            "train_config": dataclasses.asdict(self.cfg), "agent_config": to_dict(self.agent_cfg),
            "agent": self.agent.state_dict(),
            "trainer": checkpoint.to_tensors({
                "obs": self.obs, "env": env_state(self.env),
                "eval_env_rng": self.eval_env.unwrapped.np_random.bit_generator.state,
                "episode_return": self.episode_return, "episode_returns": self.episode_returns,
                "episodes": self.episodes, "metrics": self.metrics, "wall": wall,
                "log_rows": self.log_rows})})

    @classmethod
    def resume(cls, run_dir: str | Path, steps: int | None = None, quiet: bool = False,
               settings: Mapping[str, Any] | None = None, overrides: Sequence[str] = (),
               keep_settings: bool = False) -> Trainer:
        """A trainer continuing the run in `run_dir` (optionally to a new total of `steps`).

        `settings` (TrainConfig fields but steps and out) and `overrides` (`key=value` agent
        settings) are what the caller asked for: `threads` is taken, any other that differs
        from the checkpoint's raises CheckpointError naming it, unless `keep_settings` (the
        checkpoint's are used). CheckpointError too for a file that is not a trainer
        checkpoint."""
        bundle = checkpoint.load(run_dir)
        if "train_config" not in bundle:
            raise checkpoint.CheckpointError(
                f"{run_dir}: not a `python -m mopac_core train` checkpoint (no train_config)")
        cfg = TrainConfig(**bundle["train_config"])
        agent_cfg = from_dict(bundle["agent_config"])
        asked = dict(settings or {})
        cfg.threads = asked.pop("threads", cfg.threads)  # how to run, not what: may change
        if overrides:
            changed = from_dict(bundle["agent_config"])
            for assignment in overrides:
                apply_override(changed, assignment)
            asked["agent"] = to_dict(changed)
        ignored = checkpoint.require_same(
            run_dir, {**bundle["train_config"], "agent": to_dict(agent_cfg)}, asked,
            keep_settings, "--keep-checkpoint-settings")
        if ignored and not quiet:
            print(f"keeping the checkpoint's settings: {'; '.join(ignored)}", flush=True)
        cfg.out = str(run_dir)
        if steps is not None:
            cfg.steps = steps
        trainer = cls(cfg, agent_cfg, quiet)
        trainer.agent.load_state_dict(bundle["agent"])
        state = checkpoint.to_numpy(bundle["trainer"])
        trainer.obs = state["obs"]
        restore_env_state(trainer.env, state["env"])
        trainer.eval_env.unwrapped.np_random.bit_generator.state = state["eval_env_rng"]
        trainer.episode_return, trainer.episodes = state["episode_return"], state["episodes"]
        trainer.episode_returns, trainer.metrics = state["episode_returns"], state["metrics"]
        trainer.wall_offset, trainer.log_rows = state["wall"], state["log_rows"]
        trainer.logger = CSVLogger(trainer.out / "progress.csv", keep_rows=trainer.log_rows)
        return trainer

    def _write_config(self) -> None:
        config: dict[str, Any] = {"train": dataclasses.asdict(self.cfg),
                                  "agent": to_dict(self.agent_cfg)}
        (self.out / "config.json").write_text(json.dumps(config, indent=2))
