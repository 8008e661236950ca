"""Stepping the learned model like an environment: reward, next state and termination for a
batch of states, each propagated by one ensemble member."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import torch

from mopac_core.termination import TerminationFn


class DynamicsModel(Protocol):
    """What rollouts need of a model (the ensemble, or a known analytic model in tests)."""

    def step(self, obs: torch.Tensor, act: torch.Tensor, members: torch.Tensor,
             deterministic: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
        """-> reward [B], next_obs [B, o]; row i propagated by member members[i] (its mean
        prediction if `deterministic`, else a sample)."""
        ...

    def random_elites(self, n: int) -> torch.Tensor:
        """n member indices drawn from the elites."""
        ...


@dataclass
class ModelEnv:
    """A dynamics model plus the task's termination function."""

    model: DynamicsModel
    terminated: TerminationFn

    def step(self, obs: torch.Tensor, act: torch.Tensor, members: torch.Tensor,
             deterministic: bool = False) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """obs [B, o], act [B, a], members [B] -> reward [B], next_obs [B, o], done [B] bool."""
        reward, next_obs = self.model.step(obs, act, members, deterministic)
        return reward, next_obs, self.terminated(next_obs)


@dataclass
class Rollout:
    """Transitions made in the model, flattened: obs [M, o], act [M, a], rew [M],
    next_obs [M, o], done [M] (float)."""

    obs: torch.Tensor
    act: torch.Tensor
    rew: torch.Tensor
    next_obs: torch.Tensor
    done: torch.Tensor

    @classmethod
    def collect(cls, steps: list[tuple[torch.Tensor, ...]]) -> Rollout:
        """From per-step (obs, act, rew, next_obs, done, alive-before-step) tuples, keep the
        transitions of rows that had not terminated before that step."""
        fields = [torch.cat([s[i][s[5]] for s in steps]) for i in range(5)]
        fields[4] = fields[4].float()
        return cls(*fields)

    def __len__(self) -> int:
        return len(self.obs)

    def numpy(self) -> tuple:
        return tuple(x.cpu().numpy()
                     for x in (self.obs, self.act, self.rew, self.next_obs, self.done))


@torch.no_grad()
def policy_rollout(model_env: ModelEnv, policy: torch.nn.Module, start_obs: torch.Tensor,
                   horizon: int) -> Rollout:
    """MBPO's branched rollouts: from each start state follow a ~ pi(s) for `horizon` model
    steps, a random elite per sample and step; terminated rows stop."""
    obs, alive, steps = start_obs, torch.ones(len(start_obs), dtype=torch.bool), []
    for _ in range(horizon):
        act, _ = policy(obs)
        rew, next_obs, done = model_env.step(obs, act, model_env.model.random_elites(len(obs)))
        steps.append((obs, act, rew, next_obs, done, alive))
        alive = alive & ~done
        if not alive.any():
            break
        obs = next_obs
    return Rollout.collect(steps)
