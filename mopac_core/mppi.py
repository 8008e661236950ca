"""MPPI planning on the learned model (the paper's MBRL baseline): the agent acts with the
planner's first action; there is no policy network and no value function.

At each env step, K open-loop sequences u^i = clip(mu + n^i) ([H, a], n ~ N(0, sigma^2)) are
rolled through the model from the current state (one random elite per sequence), weighted by
exp((R^i - max R) / lambda), and mu becomes their weighted mean (repeated `iterations` times).
The plan is warm-started from the previous step's, shifted by one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from mopac_core.model_rollout import ModelEnv
from mopac_core.mpr import discounted_return, importance_weights


@dataclass
class MPPIConfig:
    num_samples: int = 400
    """K, candidate action sequences per plan"""
    noise_std: float = 0.5
    """sigma of the sampling noise around the mean plan"""
    temperature: float = 1.0
    """lambda of the importance weights"""
    iterations: int = 2
    """refinements of the mean plan per env step"""


class MPPIPlanner:
    """Plans one action at a time for a single env state; keeps its mean plan between calls."""

    def __init__(self, model_env: ModelEnv, act_dim: int, gamma: float, cfg: MPPIConfig):
        self.model_env, self.act_dim, self.gamma, self.cfg = model_env, act_dim, gamma, cfg
        self.plan = torch.zeros(0, act_dim)

    def reset(self) -> None:
        """Forget the warm start (call at the start of an episode)."""
        self.plan = torch.zeros(0, self.act_dim)

    @torch.no_grad()
    def act(self, obs: np.ndarray, horizon: int) -> np.ndarray:
        """Optimise the plan from obs [o] and return its first action [a]."""
        k = self.cfg.num_samples
        mean = torch.cat([self.plan[1:], torch.zeros(horizon, self.act_dim)])[:horizon]
        start = torch.as_tensor(obs, dtype=torch.float32).expand(k, -1)
        for _ in range(self.cfg.iterations):
            seqs = (mean + self.cfg.noise_std * torch.randn(k, horizon, self.act_dim)).clamp(-1, 1)
            members = self.model_env.model.random_elites(k)
            ret, _, _ = discounted_return(self.model_env, start, members, horizon, self.gamma,
                                          None, lambda t, _obs, s=seqs: s[:, t])
            w = importance_weights(ret, self.cfg.temperature)
            mean = torch.einsum("k,kta->ta", w, seqs)
        self.plan = mean
        return mean[0].cpu().numpy()
