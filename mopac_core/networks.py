"""Neural networks of SAC and the dynamics ensemble.

Stacked ("ensemble") layers evaluate E independent MLPs as one batched matrix product, so an
ensemble never loops over its members in Python. Shapes: batch B, members E.
"""

from __future__ import annotations

import itertools
import math

import torch
from torch import nn
from torch.nn import functional as F

LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0


class EnsembleLinear(nn.Module):
    """E independent affine maps: x [E, B, in] -> [E, B, out]."""

    def __init__(self, members: int, in_features: int, out_features: int):
        super().__init__()
        self.weight = nn.Parameter(torch.empty(members, in_features, out_features))
        self.bias = nn.Parameter(torch.zeros(members, 1, out_features))
        bound = 1.0 / math.sqrt(in_features)
        nn.init.uniform_(self.weight, -bound, bound)
        nn.init.uniform_(self.bias, -bound, bound)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.baddbmm(self.bias, x, self.weight)


def mlp(in_dim: int, out_dim: int, hidden: tuple[int, ...]) -> nn.Sequential:
    """ReLU MLP with the given hidden widths."""
    layers: list[nn.Module] = []
    for width in hidden:
        layers += [nn.Linear(in_dim, width), nn.ReLU(inplace=True)]
        in_dim = width
    layers.append(nn.Linear(in_dim, out_dim))
    return nn.Sequential(*layers)


class TanhGaussianPolicy(nn.Module):
    """pi(a|s): a = tanh(u), u ~ N(mu(s), sigma(s)); actions in [-1, 1]^act_dim."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...]):
        super().__init__()
        self.act_dim = act_dim
        self.net = mlp(obs_dim, 2 * act_dim, hidden)

    def forward(self, obs: torch.Tensor, deterministic: bool = False
                ) -> tuple[torch.Tensor, torch.Tensor]:
        """obs [..., obs_dim] -> action [..., act_dim], log-probability [...]."""
        mean, log_std = self.net(obs).chunk(2, dim=-1)
        if deterministic:
            u = mean
        else:
            std = log_std.clamp(LOG_STD_MIN, LOG_STD_MAX).exp()
            u = mean + std * torch.randn_like(mean)
        log_std = log_std.clamp(LOG_STD_MIN, LOG_STD_MAX)
        # log N(u; mean, std) - sum log(1 - tanh(u)^2), the latter in a numerically stable form.
        log_prob = (-0.5 * ((u - mean) / log_std.exp()).pow(2) - log_std
                    - 0.5 * math.log(2 * math.pi)).sum(-1)
        log_prob = log_prob - (2 * (math.log(2) - u - F.softplus(-2 * u))).sum(-1)
        return torch.tanh(u), log_prob


class TwinQ(nn.Module):
    """Q_1, Q_2 (s, a) as one 2-member stacked MLP: obs [B, o], act [B, a] -> [2, B]."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...], members: int = 2):
        super().__init__()
        dims = (obs_dim + act_dim, *hidden, 1)
        self.layers = nn.ModuleList(EnsembleLinear(members, i, o)
                                    for i, o in itertools.pairwise(dims))
        self.members = members

    def forward(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        x = torch.cat([obs, act], -1).expand(self.members, -1, -1)
        for layer in self.layers[:-1]:
            x = F.relu(layer(x))
        return self.layers[-1](x).squeeze(-1)


class ValueNet(nn.Module):
    """V(s): obs [B, o] -> [B]."""

    def __init__(self, obs_dim: int, hidden: tuple[int, ...]):
        super().__init__()
        self.net = mlp(obs_dim, 1, hidden)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.net(obs).squeeze(-1)
