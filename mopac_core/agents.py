"""The four agents behind one interface.

    agent.act(obs, deterministic)      -> action in [-1, 1]^a
    agent.observe(s, a, r, s', term)   add one env transition to D_env
    agent.train()                      all training due for the env steps observed so far
    agent.parts()                      what a checkpoint holds (`checkpoint.Parts`)
    agent.actor_state()                copies of the acting policy's (or planner's) weights;
                                       Actor(...) acts with them in another process

`sac`   model-free SAC on D_env.
`mbpo`  SAC on D_env u D_model, D_model filled with branched policy rollouts.
`mopac` SAC on D_env u D_model, D_model filled with model predictive rollouts (MPR).
`mbrl`  acts with MPPI on the learned model; no policy, no value function.
The environment always sees the agent's own policy (or planner): MPR only makes model data.
"""

from __future__ import annotations

import dataclasses
from abc import ABC, abstractmethod
from typing import Any

import numpy as np
import torch

from mopac_core.buffers import ReplayBuffer, sample_mixed
from mopac_core.checkpoint import Fields, Part, Parts
from mopac_core.config import AgentConfig, rollout_horizon, schedule_value
from mopac_core.device import mpr_precision
from mopac_core.ensemble import ProbabilisticEnsemble
from mopac_core.model_rollout import ModelEnv, Rollout, policy_rollout
from mopac_core.mppi import MPPIPlanner
from mopac_core.mpr import model_predictive_rollouts
from mopac_core.networks import TanhGaussianPolicy
from mopac_core.sac import SAC
from mopac_core.termination import TerminationFn


class Agent(ABC):
    """Counters, D_env, random warm-up and RNG state shared by every agent."""

    def __init__(self, obs_dim: int, act_dim: int, cfg: AgentConfig, seed: int = 0):
        self.obs_dim, self.act_dim, self.cfg = obs_dim, act_dim, cfg
        self.rng = np.random.default_rng(seed)
        torch.manual_seed(seed)
        self.env_buffer = ReplayBuffer(obs_dim, act_dim, cfg.env_buffer_size)
        self.env_steps = 0  # transitions observed
        self.trained_steps = 0  # env steps whose training is done
        self.updates = 0  # gradient steps taken

    @property
    def epoch(self) -> int:
        return self.env_steps // self.cfg.epoch_length

    @property
    def training_epoch(self) -> int:
        """Epochs completed since the random warm-up: what the schedules count (as MBPO and the
        MoPAC release do, whose epoch 0 starts after the initial exploration)."""
        return max(0, self.env_steps - self.cfg.random_steps) // self.cfg.epoch_length

    @property
    def warming_up(self) -> bool:
        return self.env_steps < self.cfg.random_steps

    def act(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray:
        if self.warming_up and not deterministic:
            return self.rng.uniform(-1.0, 1.0, self.act_dim).astype(np.float32)
        return self._act(np.asarray(obs, np.float32), deterministic)

    def observe(self, obs, act, rew, next_obs, terminated) -> None:
        self.env_buffer.add(obs, act, rew, next_obs, float(terminated))
        self.env_steps += 1

    def train(self) -> dict[str, float]:
        """Do the training due for env steps observed since the last call; return metrics.

        Every env step after the random warm-up earns updates_per_step gradient steps; a model
        fit and a round of rollouts are due at the end of the warm-up and then every
        model_train_freq env steps (once per call however many are due, rollouts per round).
        """
        if self.warming_up:
            self.trained_steps = self.env_steps
            return {}
        first = self.trained_steps < self.cfg.random_steps or self.trained_steps == 0
        rounds = self.env_steps // self.cfg.model_train_freq - (
            self.trained_steps // self.cfg.model_train_freq)
        new_steps = self.env_steps - max(self.trained_steps, self.cfg.random_steps)
        self.trained_steps = self.env_steps
        return self._train(new_steps, max(rounds, int(first)))

    def train_epochs(self, epochs: int) -> dict[str, float]:
        """`epochs` more epochs of training on the data already in D_env (offline training):
        each the model fits / rollout rounds and G gradient steps that `epoch_length` new env
        steps would earn online."""
        metrics: dict[str, float] = {}
        rounds = max(1, self.cfg.epoch_length // self.cfg.model_train_freq)
        for _ in range(epochs):
            metrics.update(self._train(self.cfg.epoch_length, rounds))
        return metrics

    def reset(self) -> None:  # noqa: B027 - optional hook, most agents keep no episode state
        """Called at the start of every episode (train or eval)."""

    def buffer_sizes(self) -> dict[str, int]:
        """`buffer/env` (and `buffer/model`): the sizes of D_env (and D_model) as logged."""
        return {"buffer/env": len(self.env_buffer)}

    @abstractmethod
    def actor_state(self) -> dict[str, Any]:
        """Copies of what acting needs (weights, plan horizon), picklable: `Actor` turns it into
        an actor in another process (random warm-up actions not included)."""

    @abstractmethod
    def _act(self, obs: np.ndarray, deterministic: bool) -> np.ndarray:
        """The agent's own action for obs [o]."""

    @abstractmethod
    def _train(self, new_steps: int, model_rounds: int) -> dict[str, float]:
        """Train for `new_steps` new env steps, with `model_rounds` model fits/rollouts due."""

    def parts(self) -> Parts:
        """What a checkpoint holds of the agent: counters, both RNGs, D_env (subclasses add
        theirs)."""
        return Parts(counts=Fields(self, "env_steps", "trained_steps", "updates"),
                     rng=Fields(self.rng.bit_generator, "state"),
                     torch_rng=Part(torch.get_rng_state, torch.set_rng_state),
                     env_buffer=self.env_buffer)


class SACAgent(Agent):
    """Model-free SAC: G gradient steps per env step on batches from D_env."""

    def __init__(self, obs_dim: int, act_dim: int, cfg: AgentConfig, seed: int = 0):
        super().__init__(obs_dim, act_dim, cfg, seed)
        self.sac = SAC(obs_dim, act_dim, cfg.sac)

    def _act(self, obs: np.ndarray, deterministic: bool) -> np.ndarray:
        return self.sac.act(obs, deterministic)

    def actor_state(self) -> dict[str, Any]:
        return {"policy": cpu_copy(self.sac.policy)}

    def _batch(self):
        return self.env_buffer.sample(self.cfg.sac.batch_size, self.rng)

    def _train(self, new_steps: int, model_rounds: int) -> dict[str, float]:
        metrics: dict[str, Any] = {}
        for _ in range(new_steps * self.cfg.updates_per_step):
            metrics = self.sac.update(self._batch())
            self.updates += 1
        return {k: float(v) for k, v in metrics.items()}

    def parts(self) -> Parts:
        return Parts(super().parts(), sac=self.sac.parts())


class _ModelBased:
    """The dynamics ensemble, fitted on D_env every model_train_freq env steps (a mixin listed
    before an `Agent` class: its `parts` add the model's to that agent's)."""

    def _init_model(self, termination: TerminationFn) -> None:
        self.model = ProbabilisticEnsemble(self.obs_dim, self.act_dim, self.cfg.model)
        self.model_env = ModelEnv(self.model, termination)
        self.fitted_steps = 0  # env steps observed at the last model fit

    def _fit_model(self) -> dict[str, float]:
        """Refit on all of D_env. Before the fit, `model/new_data_mse` scores the model on the
        transitions observed since the previous fit: data no fit has trained on."""
        if self.training_epoch > self.cfg.model_train_until_epoch:
            return {}
        data = [x.cpu().numpy() for x in self.env_buffer.all()[:4]]
        metrics = {}
        new = min(self.env_steps - self.fitted_steps, len(self.env_buffer))
        if self.fitted_steps and new:
            metrics["model/new_data_mse"] = self.model.prediction_mse(*(x[-new:] for x in data))
        self.fitted_steps = self.env_steps
        return {**metrics, **self.model.fit(*data, self.rng)}

    def parts(self) -> Parts:
        return Parts(super().parts(), model=self.model, model_optimizer=self.model.optimizer,
                     model_fit=Fields(self, "fitted_steps"))


class ModelBasedSACAgent(_ModelBased, SACAgent):
    """SAC on D_env u D_model; subclasses say how rollouts fill D_model."""

    def __init__(self, obs_dim: int, act_dim: int, cfg: AgentConfig, termination: TerminationFn,
                 seed: int = 0):
        if (cfg.real_ratio is None) == (cfg.real_ratio_schedule is None):
            raise ValueError("set exactly one of real_ratio and real_ratio_schedule (the other "
                             f"None): got {cfg.real_ratio} and {cfg.real_ratio_schedule}")
        super().__init__(obs_dim, act_dim, cfg, seed)
        self._init_model(termination)
        max_h = max(cfg.rollout_horizon[2:])
        rounds_per_epoch = max(1, cfg.epoch_length // cfg.model_train_freq)
        self.retained_rounds = rounds_per_epoch * cfg.model_retain_epochs
        self.model_buffer = ReplayBuffer(
            obs_dim, act_dim, cfg.rollout_start_states * max_h * self.retained_rounds)
        self.round_sizes: list[int] = []  # transitions of each retained round, oldest first

    @property
    def horizon(self) -> int:
        return rollout_horizon(self.cfg.rollout_horizon, self.training_epoch)

    @property
    def real_ratio(self) -> float:
        """Share of each SAC batch from D_env now (constant, or its schedule's value)."""
        if self.cfg.real_ratio_schedule is None:
            return self.cfg.real_ratio
        return schedule_value(self.cfg.real_ratio_schedule, self.training_epoch)

    def _batch(self):
        return sample_mixed(self.env_buffer, self.model_buffer, self.cfg.sac.batch_size,
                            self.real_ratio, self.rng)

    @abstractmethod
    def _rollout(self, start_obs: torch.Tensor) -> tuple[Rollout, dict[str, float]]:
        """Model transitions from start states [N, o] (MBPO and MoPAC differ only here)."""

    def _train(self, new_steps: int, model_rounds: int) -> dict[str, float]:
        metrics: dict[str, float] = {}
        if model_rounds:
            metrics.update(self._fit_model())
        for _ in range(model_rounds):
            start = self.env_buffer.sample(self.cfg.rollout_start_states, self.rng).obs
            rollout, stats = self._rollout(start)
            self._store_round(rollout)
            metrics.update(stats, **{"rollout/transitions": float(len(rollout)),
                                     "rollout/horizon": float(self.horizon),
                                     "train/real_ratio": self.real_ratio})
        return {**metrics, **super()._train(new_steps, 0)}

    def _store_round(self, rollout: Rollout) -> None:
        """Make D_model the newest `retained_rounds` rounds (model_retain_epochs epochs, whatever
        the horizon): drop the rounds that fall out of retention first, then add this one, so
        the add never overwrites a round that is still counted."""
        if len(rollout) == 0:
            raise RuntimeError("a rollout round made no model transitions: D_model would hold "
                               "nothing for the SAC batches")
        while len(self.round_sizes) >= self.retained_rounds:
            self.model_buffer.drop_oldest(self.round_sizes.pop(0))
        free = self.model_buffer.capacity - len(self.model_buffer)
        if len(rollout) > free:
            raise RuntimeError(f"D_model (capacity {self.model_buffer.capacity}) has room for "
                               f"{free} transitions, the round made {len(rollout)}")
        self.model_buffer.add(*rollout.numpy())
        self.round_sizes.append(len(rollout))

    def buffer_sizes(self) -> dict[str, int]:
        return {**super().buffer_sizes(), "buffer/model": len(self.model_buffer)}

    def parts(self) -> Parts:
        return Parts(super().parts(), model_buffer=self.model_buffer,
                     rounds=Fields(self, "round_sizes"))


class MBPOAgent(ModelBasedSACAgent):
    """Branched policy rollouts of the scheduled horizon."""

    def _rollout(self, start_obs: torch.Tensor) -> tuple[Rollout, dict[str, float]]:
        return policy_rollout(self.model_env, self.sac.policy, start_obs, self.horizon), {}


class MoPACAgent(ModelBasedSACAgent):
    """Model predictive rollouts with the target value network as terminal value. `precision`
    says whether they run in bfloat16 (`mpr.bf16`, resolved for this CPU)."""

    def __init__(self, obs_dim: int, act_dim: int, cfg: AgentConfig, termination: TerminationFn,
                 seed: int = 0):
        super().__init__(obs_dim, act_dim, cfg, termination, seed)
        bf16, self.precision = mpr_precision(cfg.mpr.bf16)
        self._mpr = dataclasses.replace(cfg.mpr, bf16=bf16)

    def _rollout(self, start_obs: torch.Tensor) -> tuple[Rollout, dict[str, float]]:
        return model_predictive_rollouts(self.model_env, self.sac.policy, self.sac.terminal_value,
                                         start_obs, self.horizon, self.cfg.sac.gamma, self._mpr)


class MBRLAgent(_ModelBased, Agent):
    """MPPI on the learned model, planning horizon annealed by rollout_horizon."""

    def __init__(self, obs_dim: int, act_dim: int, cfg: AgentConfig, termination: TerminationFn,
                 seed: int = 0):
        super().__init__(obs_dim, act_dim, cfg, seed)
        self._init_model(termination)
        self.planner = MPPIPlanner(self.model_env, act_dim, cfg.sac.gamma, cfg.mppi)

    def reset(self) -> None:
        self.planner.reset()

    def _act(self, obs: np.ndarray, deterministic: bool) -> np.ndarray:
        return self.planner.act(obs, rollout_horizon(self.cfg.rollout_horizon, self.training_epoch))

    def actor_state(self) -> dict[str, Any]:
        return {"model": cpu_copy(self.model),
                "horizon": rollout_horizon(self.cfg.rollout_horizon, self.training_epoch)}

    def _train(self, new_steps: int, model_rounds: int) -> dict[str, float]:
        return self._fit_model() if model_rounds else {}

    def parts(self) -> Parts:
        return Parts(super().parts(), plan=Fields(self.planner, "plan"))


class Actor:
    """Acting from an agent's `actor_state()` in this or another process: the SAC policy, or for
    MBRL an MPPI planner on the model (`termination` needed). `load(state)` takes newer weights
    into the same modules (cheap: no new networks)."""

    def __init__(self, cfg: AgentConfig, obs_dim: int, act_dim: int, state: dict[str, Any],
                 termination: TerminationFn | None = None):
        self.obs_dim, self.act_dim = obs_dim, act_dim
        self.policy: TanhGaussianPolicy | None = None
        self.planner: MPPIPlanner | None = None
        if "policy" in state:
            self.policy = TanhGaussianPolicy(obs_dim, act_dim, cfg.sac.hidden)
        else:
            if termination is None:
                raise ValueError("an MBRL actor needs the task's termination function")
            model = ProbabilisticEnsemble(obs_dim, act_dim, cfg.model)
            self.planner = MPPIPlanner(ModelEnv(model, termination), act_dim, cfg.sac.gamma,
                                       cfg.mppi)
        self.load(state)

    def load(self, state: dict[str, Any]) -> None:
        if self.policy is not None:
            self.policy.load_state_dict(state["policy"])
        else:
            self.planner.model_env.model.load_state_dict(state["model"])
            self.horizon = state["horizon"]

    @torch.no_grad()
    def __call__(self, obs: np.ndarray, deterministic: bool) -> np.ndarray:
        if self.policy is not None:
            obs_t = torch.as_tensor(obs, dtype=torch.float32)
            return self.policy(obs_t, deterministic)[0].cpu().numpy()
        return self.planner.act(np.asarray(obs, np.float32), self.horizon)


def cpu_copy(module: torch.nn.Module) -> dict[str, torch.Tensor]:
    """A copy of the module's state_dict in CPU memory, whatever device it trains on."""
    return {k: v.detach().to("cpu", copy=True) for k, v in module.state_dict().items()}


def make_agent(obs_dim: int, act_dim: int, cfg: AgentConfig, termination: TerminationFn,
               seed: int = 0) -> Agent:
    """The agent of cfg.algo."""
    if cfg.algo == "sac":
        return SACAgent(obs_dim, act_dim, cfg, seed)
    cls = {"mopac": MoPACAgent, "mbpo": MBPOAgent, "mbrl": MBRLAgent}[cfg.algo]
    return cls(obs_dim, act_dim, cfg, termination, seed)
