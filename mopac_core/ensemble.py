"""Probabilistic ensemble dynamics model f_rho(s, a) -> N(mean, var) over [reward, s' - s].

E members, each a swish MLP with a Gaussian head, stored as stacked weights and evaluated in one
batched product. Inputs are standardised; log-variance is kept between learned bounds. As in
MBPO, every fit splits a fresh holdout set off D_env, trains each member on its own bootstrap
resample of the rest, and early-stops on the holdout with the best score reset at the start of
the fit (so a refit always moves to the newest data); the `elites` with the lowest holdout MSE
are the ones rollouts sample from. In rollouts every sample is propagated by exactly one member
(`step`), never by all of them.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from mopac_core.networks import EnsembleLinear

INPUT_CLAMP = 100.0  # standardised inputs beyond +-100 std are clamped: keeps extreme states finite


@dataclass
class EnsembleConfig:
    members: int = 7
    """ensemble size N"""
    elites: int = 5
    """members with the lowest holdout MSE used for rollouts"""
    hidden: int = 200
    """width of each hidden layer"""
    layers: int = 4
    """number of hidden layers"""
    weight_decay: tuple[float, ...] = (2.5e-5, 5e-5, 7.5e-5, 7.5e-5, 1e-4)
    """L2 coefficient per layer (hidden layers then output layer)"""
    lr: float = 1e-3
    """Adam learning rate"""
    batch_size: int = 256
    """minibatch per member"""
    holdout_ratio: float = 0.2
    """share of D_env held out for early stopping and elite selection"""
    max_holdout: int = 5000
    """cap on the holdout size"""
    patience: int = 5
    """stop after this many epochs in which no member improved by more than min_improvement"""
    min_improvement: float = 0.01
    """relative holdout improvement that counts (1 %)"""
    max_epochs: int = 200
    """hard cap on epochs per fit"""
    logvar_penalty: float = 0.01
    """coefficient on sum(max_logvar) - sum(min_logvar)"""
    inference_rows: int = 512
    """rows per member evaluated at a time without gradients (all members still in one batched
    product per layer): the activations stay in cache, 60 % instead of 42 % of this machine's
    sgemm rate for 8192 rows per member (bench/bench_model.py)"""


class ProbabilisticEnsemble(nn.Module):
    """The dynamics ensemble. Shapes: obs [B, o], act [B, a], targets [B, 1 + o]."""

    def __init__(self, obs_dim: int, act_dim: int, cfg: EnsembleConfig | None = None):
        super().__init__()
        self.cfg = cfg = cfg or EnsembleConfig()
        if len(cfg.weight_decay) != cfg.layers + 1:
            raise ValueError(f"weight_decay needs {cfg.layers + 1} values, one per layer")
        self.obs_dim, self.act_dim = obs_dim, act_dim
        in_dim, self.out_dim = obs_dim + act_dim, 1 + obs_dim
        dims = (in_dim, *([cfg.hidden] * cfg.layers), 2 * self.out_dim)
        self.layers = nn.ModuleList(EnsembleLinear(cfg.members, i, o)
                                    for i, o in itertools.pairwise(dims))
        self.max_logvar = nn.Parameter(torch.full((self.out_dim,), 0.5))
        self.min_logvar = nn.Parameter(torch.full((self.out_dim,), -10.0))
        self.register_buffer("in_mean", torch.zeros(in_dim))
        self.register_buffer("in_std", torch.ones(in_dim))
        self.register_buffer("elites", torch.arange(cfg.elites))
        self.optimizer = torch.optim.Adam(self.parameters(), lr=cfg.lr, fused=True)

    # -- evaluation -------------------------------------------------------------------------
    def forward(self, x: torch.Tensor, members: torch.Tensor | None = None
                ) -> tuple[torch.Tensor, torch.Tensor]:
        """x [E', B, in] raw inputs -> mean, logvar [E', B, 1 + o] of the chosen members
        (all E when `members` is None). Without gradients, B is taken `inference_rows` at a
        time."""
        params = [(layer.weight, layer.bias) if members is None
                  else (layer.weight[members], layer.bias[members]) for layer in self.layers]
        x = ((x - self.in_mean) / self.in_std).clamp_(-INPUT_CLAMP, INPUT_CLAMP)
        if torch.is_grad_enabled():  # autograd needs silu's input: not in place
            out = self._mlp(x, params, inplace=False)
        else:
            out = torch.cat([self._mlp(rows, params, inplace=True)
                             for rows in x.split(self.cfg.inference_rows, dim=1)], dim=1)
        mean, logvar = out.chunk(2, dim=-1)
        logvar = self.max_logvar - F.softplus(self.max_logvar - logvar)
        logvar = self.min_logvar + F.softplus(logvar - self.min_logvar)
        return mean, logvar

    @staticmethod
    def _mlp(x: torch.Tensor, params: list[tuple[torch.Tensor, torch.Tensor]],
             inplace: bool) -> torch.Tensor:
        for i, (w, b) in enumerate(params):
            x = torch.baddbmm(b, x, w)
            if i < len(params) - 1:
                x = F.silu(x, inplace=inplace)
        return x

    @torch.no_grad()
    def predict(self, obs: torch.Tensor, act: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Every member on every input: mean, var [E, B, 1 + o]."""
        x = torch.cat([obs, act], -1).expand(self.cfg.members, -1, -1)
        mean, logvar = self(x)
        return mean, logvar.exp()

    def random_elites(self, n: int) -> torch.Tensor:
        """n member indices drawn uniformly from the elites."""
        return self.elites[torch.randint(len(self.elites), (n,))]

    @torch.no_grad()
    def step(self, obs: torch.Tensor, act: torch.Tensor, members: torch.Tensor,
             deterministic: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
        """Propagate row i through member members[i] only: reward [B], next_obs [B, o].

        Rows are grouped by member into one padded [E', max_count, in] batch, so the cost is one
        member evaluation per row, done in a single batched product.
        """
        x = torch.cat([obs, act], -1)
        order = torch.argsort(members, stable=True)
        sorted_members = members[order]
        used, counts = torch.unique_consecutive(sorted_members, return_counts=True)
        slot = torch.repeat_interleave(torch.arange(len(used)), counts)
        starts = torch.cumsum(counts, 0) - counts
        pos = torch.arange(len(x)) - torch.repeat_interleave(starts, counts)
        padded = x.new_zeros(len(used), int(counts.max()), x.shape[-1])
        padded[slot, pos] = x[order]
        mean, logvar = self(padded, used)
        mean, logvar = mean[slot, pos], logvar[slot, pos]
        out = mean if deterministic else mean + torch.randn_like(mean) * (0.5 * logvar).exp()
        result = torch.empty_like(out)
        result[order] = out
        return result[:, 0], obs + result[:, 1:]

    # -- training ---------------------------------------------------------------------------
    def loss(self, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        """Gaussian NLL summed over members + log-variance bound penalty + per-layer L2."""
        mean, logvar = self(x)
        nll = ((mean - y).pow(2) * torch.exp(-logvar) + logvar).mean((1, 2)).sum()
        bounds = self.cfg.logvar_penalty * (self.max_logvar.sum() - self.min_logvar.sum())
        decay = sum(wd * 0.5 * layer.weight.pow(2).sum()
                    for wd, layer in zip(self.cfg.weight_decay, self.layers))
        return nll + bounds + decay

    @torch.no_grad()
    def holdout_mse(self, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        """MSE of each member's mean on (x [N, in], y [N, out]): [E]."""
        mean, _ = self(x.expand(self.cfg.members, -1, -1))
        return (mean - y).pow(2).mean((1, 2))

    def fit(self, obs: np.ndarray, act: np.ndarray, rew: np.ndarray, next_obs: np.ndarray,
            rng: np.random.Generator) -> dict[str, float]:
        """Train on transitions until the holdout stops improving; choose the elites.

        Returns metrics: `model/holdout_mse` (mean over elites on this fit's holdout, which this
        fit never trained on), `model/train_loss`, `model/epochs`.
        """
        cfg = self.cfg
        x = torch.as_tensor(np.concatenate([obs, act], -1), dtype=torch.float32)
        y = torch.as_tensor(np.concatenate([rew[:, None], next_obs - obs], -1),
                            dtype=torch.float32)
        perm = torch.as_tensor(rng.permutation(len(x)))
        n_hold = self.holdout_size(len(x))
        hold, train = perm[:n_hold], perm[n_hold:]
        x_train, y_train = x[train], y[train]
        x_hold, y_hold = (x[hold], y[hold]) if n_hold else (x_train, y_train)
        std = x_train.std(0) if len(x_train) > 1 else torch.ones(x.shape[1])
        self.in_mean.copy_(x_train.mean(0))
        self.in_std.copy_(torch.where(std < 1e-12, torch.ones_like(std), std))

        best = torch.full((cfg.members,), float("inf"))  # reset: the first epoch always counts
        best_state = {k: v.clone() for k, v in self.state_dict().items()}
        stale, epoch, train_loss = 0, 0, float("nan")
        n = len(x_train)
        bootstrap = torch.as_tensor(rng.integers(0, n, (cfg.members, n)))
        while stale < cfg.patience and epoch < cfg.max_epochs:
            epoch += 1
            order = torch.as_tensor(np.argsort(rng.random((cfg.members, n)), axis=1))
            idx = torch.gather(bootstrap, 1, order)  # each member's resample, shuffled
            for start in range(0, n, cfg.batch_size):
                b = idx[:, start:start + cfg.batch_size]
                loss = self.loss(x_train[b], y_train[b])
                self.optimizer.zero_grad(set_to_none=True)
                loss.backward()
                self.optimizer.step()
                train_loss = loss.item() / cfg.members
            mse = self.holdout_mse(x_hold, y_hold)
            improved = mse < best * (1.0 - cfg.min_improvement)
            if improved.any():
                best = torch.where(improved, mse, best)
                self._keep_members(best_state, improved)
                stale = 0
            else:
                stale += 1
        self._restore_members(best_state)
        return {"model/holdout_mse": self.select_elites(x_hold, y_hold),
                "model/train_loss": train_loss, "model/epochs": float(epoch)}

    def prediction_mse(self, obs: np.ndarray, act: np.ndarray, rew: np.ndarray,
                       next_obs: np.ndarray) -> float:
        """Mean over the elites of the MSE of their mean prediction of [reward, s' - s] on
        these transitions [N, ...] (e.g. the ones collected since the last fit)."""
        x = torch.as_tensor(np.concatenate([obs, act], -1), dtype=torch.float32)
        y = torch.as_tensor(np.concatenate([rew[:, None], next_obs - obs], -1),
                            dtype=torch.float32)
        return self.holdout_mse(x, y)[self.elites].mean().item()

    def holdout_size(self, n: int) -> int:
        """Transitions held out of n: min(holdout_ratio * n, max_holdout)."""
        return min(int(n * self.cfg.holdout_ratio), self.cfg.max_holdout)

    def select_elites(self, x: torch.Tensor, y: torch.Tensor) -> float:
        """Make the members with the lowest MSE on (x, y) the elites; return their mean MSE."""
        mse = self.holdout_mse(x, y)
        self.elites.copy_(torch.argsort(mse)[: self.cfg.elites])
        return mse[self.elites].mean().item()

    def _keep_members(self, snapshot: dict, members: torch.Tensor) -> None:
        """Copy the current weights of `members` (bool [E]) into `snapshot`."""
        for name, layer in self.layers.named_children():
            for p in ("weight", "bias"):
                key = f"layers.{name}.{p}"
                snapshot[key][members] = getattr(layer, p).detach()[members]
        for key in ("max_logvar", "min_logvar"):  # shared bounds follow the latest improvement
            snapshot[key] = getattr(self, key).detach().clone()

    def _restore_members(self, snapshot: dict) -> None:
        with torch.no_grad():
            for name, layer in self.layers.named_children():
                layer.weight.copy_(snapshot[f"layers.{name}.weight"])
                layer.bias.copy_(snapshot[f"layers.{name}.bias"])
            self.max_logvar.copy_(snapshot["max_logvar"])
            self.min_logvar.copy_(snapshot["min_logvar"])
