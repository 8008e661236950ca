"""Hyperparameters: one dataclass per agent, defaults from the original MoPAC/MBPO settings,
and per-environment presets (sources and deviations: docs/architecture.md, "Settings and
their sources")."""

from __future__ import annotations

import ast
import dataclasses
from dataclasses import dataclass, field
from typing import Any

from mopac_core.ensemble import EnsembleConfig
from mopac_core.envs import import_env_module
from mopac_core.mppi import MPPIConfig
from mopac_core.mpr import MPRConfig
from mopac_core.sac import SACConfig

ALGOS = ("mopac", "mbpo", "sac", "mbrl")


@dataclass
class AgentConfig:
    algo: str = "mopac"
    """one of mopac, mbpo, sac, mbrl"""
    sac: SACConfig = field(default_factory=SACConfig)
    """SAC networks and losses (mopac, mbpo, sac)"""
    model: EnsembleConfig = field(default_factory=EnsembleConfig)
    """dynamics ensemble (mopac, mbpo, mbrl)"""
    mpr: MPRConfig = field(default_factory=MPRConfig)
    """model predictive rollouts (mopac)"""
    mppi: MPPIConfig = field(default_factory=MPPIConfig)
    """MPPI planner (mbrl)"""
    random_steps: int = 5000
    """env steps with uniformly random actions before any training"""
    updates_per_step: int = 20
    """G, SAC gradient steps per env step"""
    real_ratio: float | None = 0.8
    """share of each SAC batch drawn from D_env (the rest from D_model); None when
    real_ratio_schedule sets it"""
    real_ratio_schedule: tuple[float, float, float, float] | None = None
    """(epoch_a, epoch_b, r_a, r_b): the share annealed like `rollout_horizon` instead (MoPAC's
    HalfCheetah: 0.2 -> 0.8 over epochs 0-70); exactly one of the two is set"""
    model_train_freq: int = 250
    """env steps between model fits; one round of rollouts follows each fit"""
    rollout_start_states: int = 10_000
    """start states sampled from D_env per rollout round"""
    rollout_horizon: tuple[int, int, int, int] = (1, 1, 5, 5)
    """(epoch_a, epoch_b, H_a, H_b): horizon H_a until epoch_a, linear to H_b at epoch_b
    (rounded down, as MBPO does); epochs count from the end of the random warm-up"""
    model_retain_epochs: int = 1
    """D_model keeps the rollouts of this many epochs"""
    model_train_until_epoch: int = 1_000_000
    """stop refitting the model after this epoch (counted like the schedules)"""
    epoch_length: int = 1000
    """env steps per epoch (horizon schedules count epochs)"""
    env_buffer_size: int = 1_000_000
    """capacity of D_env"""


def schedule_value(schedule: tuple[float, float, float, float], epoch: int) -> float:
    """Value of the linear schedule (epoch_a, epoch_b, y_a, y_b) at `epoch`: y_a until epoch_a,
    linear to y_b at epoch_b, y_b after (MBPO's `rollout_schedule`)."""
    ea, eb, ya, yb = schedule
    if epoch <= ea:
        return ya
    return ya + min(1.0, (epoch - ea) / max(eb - ea, 1e-9)) * (yb - ya)


def rollout_horizon(schedule: tuple[int, int, int, int], epoch: int) -> int:
    """Horizon of the schedule at `epoch`, rounded down as in MBPO (`int(y)`)."""
    return int(schedule_value(schedule, epoch))


# Per-task settings and where they come from: MBPO's release (jannerm/mbpo, examples/config) for
# MBPO's target entropies, rollout schedules and updates per step; the MoPAC release
# (dnandha/mopac, mopac/examples/config) for MoPAC's real ratios, horizon and model-training
# stop. Deviations from a source, each with its reason:
# - MoPAC's target entropy: the release sets 0 for every task; here MoPAC takes MBPO's
#   per-task entropy, so that MoPAC and MBPO differ in their rollouts and real_ratio only (the
#   Hopper comparison in docs/benchmarks.md was measured so).
# - MoPAC's random warm-up on InvertedPendulum: the release's 5,000 steps are 20 epochs of
#   random actions on a task MBPO solves by ~5k steps; both algorithms take MBPO's 500 here.
# Tasks of installed packages register theirs (`register_task`; the hand's: mopac_ros.sim.gym_envs).
_TASKS: dict[str, dict[str, Any]] = {
    "Hopper": {"target_entropy": -1.0, "mbpo_horizon": (20, 150, 1, 15)},
    "Walker2d": {"target_entropy": -3.0, "mbpo_horizon": (20, 150, 1, 1)},
    "HalfCheetah": {"target_entropy": -3.0, "mbpo_horizon": (20, 150, 1, 1),
                    "updates_per_step": 40, "mopac_real_ratio_schedule": (0, 70, 0.2, 0.8)},
    "Ant": {"target_entropy": -4.0, "mbpo_horizon": (20, 100, 1, 25)},
    "InvertedPendulum": {"target_entropy": -0.05, "mbpo_horizon": (1, 15, 1, 1),
                         "updates_per_step": 10, "random_steps": 500, "epoch_length": 250,
                         "mopac_horizon": (1, 1, 5, 5), "mopac_real_ratio": 0.05},
}


def register_task(name: str, settings: dict[str, Any]) -> None:
    """Make `settings` (keys as in `_TASKS`) the preset of the Gymnasium ids named `name*`."""
    _TASKS[name] = settings


def preset(env_id: str, algo: str, **overrides: Any) -> AgentConfig:
    """The AgentConfig for `algo` on a Gymnasium id (e.g. `Hopper-v5`, `OpenHandValve-v0`);
    `overrides` set top-level fields afterwards."""
    if algo not in ALGOS:
        raise ValueError(f"unknown algo {algo!r}; choose one of {', '.join(ALGOS)}")
    import_env_module(env_id)
    name = env_id.split(":")[-1].split("-")[0]
    task = next((t for key, t in _TASKS.items() if name.startswith(key)), {})
    cfg = AgentConfig(algo=algo)
    cfg.sac.target_entropy = task.get("target_entropy")
    for key in ("random_steps", "epoch_length", "updates_per_step"):
        if key in task:
            setattr(cfg, key, task[key])
    if algo == "mopac":
        cfg.real_ratio_schedule = task.get("mopac_real_ratio_schedule")
        cfg.real_ratio = None if cfg.real_ratio_schedule else task.get("mopac_real_ratio", 0.8)
        cfg.rollout_horizon = task.get("mopac_horizon", (1, 1, 5, 5))
        cfg.model_train_until_epoch = task.get("mopac_model_train_until_epoch", 70)
    elif algo == "mbpo":
        cfg.real_ratio = 0.05
        cfg.rollout_horizon = task.get("mbpo_horizon", (1, 1, 1, 1))
        cfg.rollout_start_states = 400 * cfg.model_train_freq
    elif algo == "sac":
        cfg.updates_per_step = 1
        cfg.real_ratio = 1.0
        cfg.sac.target_entropy = None
    elif algo == "mbrl":
        cfg.rollout_horizon = (0, 10, 5, 15)
    return dataclasses.replace(cfg, **overrides)


def apply_override(cfg: AgentConfig, assignment: str) -> None:
    """Apply `a.b=value` (value as a Python literal, else a string), e.g. `mpr.num_samples=50`.

    Raises KeyError for a setting that does not exist."""
    key, _, text = assignment.partition("=")
    *path, name = key.strip().split(".")
    target: Any = cfg
    for part in path:
        target = getattr(target, part, None)
    if not dataclasses.is_dataclass(target) or name not in {
            f.name for f in dataclasses.fields(target)}:
        raise KeyError(f"{key}: no such agent setting")
    try:
        value = ast.literal_eval(text.strip())
    except (ValueError, SyntaxError):
        value = text.strip()
    setattr(target, name, tuple(value) if isinstance(value, list) else value)


def to_dict(cfg: AgentConfig) -> dict[str, Any]:
    return dataclasses.asdict(cfg)


def from_dict(data: dict[str, Any]) -> AgentConfig:
    nested = {"sac": SACConfig, "model": EnsembleConfig, "mpr": MPRConfig, "mppi": MPPIConfig}
    kwargs = {k: (nested[k](**_tuples(v)) if k in nested else v) for k, v in data.items()}
    return AgentConfig(**_tuples(kwargs))


def _tuples(d: dict[str, Any]) -> dict[str, Any]:
    return {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}
