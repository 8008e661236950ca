"""Analytic dynamics models for testing planners: exact, so outcomes can be computed."""

from __future__ import annotations

import torch


class PointMass:
    """s' = s + 0.5 a (first coordinate), reward = -|s'_0 - goal|: the best actions drive s_0
    to `goal`. Deterministic; `members` are ignored. A state with s_0 > `terminal_above`
    terminates (see `terminated`)."""

    def __init__(self, goal: float = 1.0, terminal_above: float = float("inf")):
        self.goal, self.terminal_above = goal, terminal_above
        self.calls: list[int] = []

    def step(self, obs: torch.Tensor, act: torch.Tensor, members: torch.Tensor,
             deterministic: bool = False):
        self.calls.append(len(obs))
        next_obs = obs.clone()
        next_obs[:, 0] = obs[:, 0] + 0.5 * act[:, 0]
        return -(next_obs[:, 0] - self.goal).abs(), next_obs

    def random_elites(self, n: int) -> torch.Tensor:
        return torch.zeros(n, dtype=torch.long)

    def terminated(self, next_obs: torch.Tensor) -> torch.Tensor:
        return next_obs[:, 0] > self.terminal_above


class ZeroPolicy(torch.nn.Module):
    """pi(s) = 0 for every state (MPR's noise alone explores)."""

    act_dim = 1

    def forward(self, obs: torch.Tensor, deterministic: bool = False):
        return torch.zeros(len(obs), 1), torch.zeros(len(obs))
