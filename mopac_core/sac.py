"""Soft Actor-Critic as MoPAC uses it: tanh-Gaussian policy, twin Q with target copies, a state
value network V with a target copy (the terminal value of model predictive rollouts), and an
automatically tuned temperature alpha.

Losses (batch of (s, a, r, s', d) from D = D_env u D_model):
    y        = r + gamma (1 - d) (min_j Qbar_j(s', a') - alpha log pi(a'|s')),  a' ~ pi(s')
    J_Q      = 1/2 sum_j E[(Q_j(s, a) - y)^2]
    J_V      = 1/2 E[(V(s) - (min_j Q_j(s, a~) - alpha log pi(a~|s)))^2],        a~ ~ pi(s)
    J_pi     = E[alpha log pi(a~|s) - min_j Q_j(s, a~)]
    J_alpha  = -E[log alpha (log pi(a~|s) + target_entropy)]
All four are minimised from one backward pass (the policy loss sees Q through detached
parameters, so its gradient reaches only the policy), with one fused Adam step (one kernel over
all parameters: 0.6 ms against 1.4 ms for the foreach step); targets follow by Polyak averaging
with rate tau.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch.func import functional_call

from mopac_core.buffers import Batch
from mopac_core.checkpoint import Part, Parts
from mopac_core.networks import TanhGaussianPolicy, TwinQ, ValueNet


@dataclass
class SACConfig:
    hidden: tuple[int, ...] = (256, 256)
    """hidden widths of the policy, twin Q and V networks"""
    lr: float = 3e-4
    """Adam learning rate of every network and of log alpha"""
    batch_size: int = 256
    """transitions per gradient step"""
    gamma: float = 0.99
    """discount"""
    tau: float = 5e-3
    """Polyak rate of the target networks"""
    target_entropy: float | None = None
    """entropy target of the temperature; None means -act_dim"""
    init_alpha: float = 1.0
    """initial temperature"""
    auto_alpha: bool = True
    """tune alpha towards the target entropy"""


class SAC:
    """Networks, optimiser and update of SAC; knows nothing about buffers or environments."""

    def __init__(self, obs_dim: int, act_dim: int, cfg: SACConfig | None = None):
        self.cfg = cfg = cfg or SACConfig()
        self.policy = TanhGaussianPolicy(obs_dim, act_dim, cfg.hidden)
        self.q = TwinQ(obs_dim, act_dim, cfg.hidden)
        self.q_target = TwinQ(obs_dim, act_dim, cfg.hidden)
        self.v = ValueNet(obs_dim, cfg.hidden)
        self.v_target = ValueNet(obs_dim, cfg.hidden)
        self.q_target.load_state_dict(self.q.state_dict())
        self.v_target.load_state_dict(self.v.state_dict())
        for p in (*self.q_target.parameters(), *self.v_target.parameters()):
            p.requires_grad_(False)
        self.log_alpha = torch.tensor(float(np.log(cfg.init_alpha)), requires_grad=cfg.auto_alpha)
        self.target_entropy = float(-act_dim if cfg.target_entropy is None else cfg.target_entropy)
        params = [*self.policy.parameters(), *self.q.parameters(), *self.v.parameters()]
        if cfg.auto_alpha:
            params.append(self.log_alpha)
        self.optimizer = torch.optim.Adam(params, lr=cfg.lr, fused=True)
        self._online = [*self.q.parameters(), *self.v.parameters()]
        self._targets = [*self.q_target.parameters(), *self.v_target.parameters()]

    @property
    def alpha(self) -> float:
        return float(self.log_alpha.detach().exp())

    @torch.no_grad()
    def act(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray:
        """obs [o] or [B, o] -> action in [-1, 1], same leading shape."""
        action, _ = self.policy(torch.as_tensor(obs, dtype=torch.float32), deterministic)
        return action.cpu().numpy()

    @torch.no_grad()
    def terminal_value(self, obs: torch.Tensor) -> torch.Tensor:
        """V_target(s): obs [B, o] -> [B]."""
        return self.v_target(obs)

    def update(self, batch: Batch) -> dict[str, torch.Tensor]:
        """One gradient step on every loss; returns detached scalars for logging."""
        obs, act, rew, next_obs, done = batch
        alpha = self.log_alpha.detach().exp()
        with torch.no_grad():
            next_act, next_logp = self.policy(next_obs)
            next_q = self.q_target(next_obs, next_act).min(0).values
            y = rew + self.cfg.gamma * (1.0 - done) * (next_q - alpha * next_logp)
        q_loss = 0.5 * (self.q(obs, act) - y).pow(2).mean(1).sum()

        new_act, logp = self.policy(obs)
        frozen = {k: v.detach() for k, v in self.q.named_parameters()}
        q_new = functional_call(self.q, frozen, (obs, new_act)).min(0).values
        v_loss = 0.5 * (self.v(obs) - (q_new - alpha * logp).detach()).pow(2).mean()
        pi_loss = (alpha * logp - q_new).mean()
        alpha_loss = -(self.log_alpha * (logp.detach() + self.target_entropy)).mean()

        self.optimizer.zero_grad(set_to_none=True)
        (q_loss + v_loss + pi_loss + alpha_loss * self.cfg.auto_alpha).backward()
        self.optimizer.step()
        with torch.no_grad():
            torch._foreach_lerp_(self._targets, self._online, self.cfg.tau)
        return {"sac/q_loss": q_loss.detach(), "sac/v_loss": v_loss.detach(),
                "sac/pi_loss": pi_loss.detach(), "sac/alpha": alpha,
                "sac/entropy": -logp.detach().mean()}

    def parts(self) -> Parts:
        """What a checkpoint holds: every network, log alpha and the optimiser."""
        return Parts(policy=self.policy, q=self.q, q_target=self.q_target, v=self.v,
                     v_target=self.v_target,
                     log_alpha=Part(self.log_alpha.detach,
                                    lambda saved: self.log_alpha.detach().copy_(saved)),
                     optimizer=self.optimizer)
