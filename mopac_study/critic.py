"""What a run's critic learned from, read from its checkpoint: per replay buffer (D_env, and
D_model for the model-based agents) the rewards, the critic's value at the batch's states and at
their next states, how sharply it depends on the action, how far the buffer's actions lie from
the current policy's, and how far the next states lie from any state the environment produced.

    python -m mopac_study critic runs/study/valve/mbpo/seed0 runs/study/valve/sac/seed0
    python -m mopac_study critic RUN/checkpoint_2500.pt   (a snapshot: --snapshot-every)
    python -m mopac_study critic --value RUN...   (and Q against the returns it estimates)

A critic bootstraps its target at next states s'. Real s' are states the env produced and also
appear as training states; model-predicted s' can lie where no real state is (`s'_distance`),
and there Q is extrapolation. When most of a batch comes from D_model that extrapolation can
carry Q far above any return the rewards allow (`q` against `reward_scale`), the policy then
follows the critic's error, and the temperature rises to hold the entropy target against a
critic that is steep in the action (`q_action_spread`). `--value` scores Q where it matters, at
the states and actions of the policy in the real task, against the soft returns that follow
(`value_error`): above them the critic overestimates.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from mopac_core.agents import Agent
from mopac_core.trainer import load_agent

BATCH = 4096
"""states sampled from each buffer"""
ACTIONS = 32
"""random actions per state for the action spread of Q"""
SPREAD_STATES = 512
"""states the action spread is measured at"""
VALUE_EPISODES = 10
"""episodes of the policy in the real task against which its critic is scored"""
VALUE_TAIL = 500
"""steps each of them runs past the time limit (gamma^500 = 0.007 at gamma 0.99)"""


def nearest_distance(points: torch.Tensor, reference: torch.Tensor, scale: torch.Tensor
                     ) -> torch.Tensor:
    """[n] Euclidean distance of each of points [n, d] to its nearest row of reference [m, d]
    other than itself (rows equal to the point are skipped: a real s' is the next
    transition's s), both divided by `scale` [d] first (per-dimension standard deviations)."""
    p, r = points / scale, reference / scale
    distances = [torch.cdist(chunk, r) for chunk in p.split(1024)]
    return torch.cat([d.masked_fill(d == 0.0, math.inf).min(1).values for d in distances])


def action_offset(stored: torch.Tensor, mean: torch.Tensor, sampled: torch.Tensor) -> float:
    """How far stored actions [n, a] lie from the policy's deterministic actions `mean` [n, a]
    at their states, relative to the policy's samples `sampled` [n, a] there (root mean
    squares): 0 = the mean action itself, 1 = as far as a sample."""
    spread = (sampled - mean).pow(2).mean().sqrt().clamp_min(1e-12)
    return float((stored - mean).pow(2).mean().sqrt() / spread)


def at_bound(actions: torch.Tensor, margin: float = 0.05) -> float:
    """Share of the coordinates of `actions` [n, a] within `margin` of a bound of [-1, 1] or
    beyond it (margin 0: the share outside [-1, 1])."""
    return float((actions.abs() > 1.0 - margin).float().mean())


def top_rewards(reward: torch.Tensor, real: torch.Tensor) -> float:
    """Share of `reward` [n] above the 90th percentile of the real rewards `real` [m]."""
    return float((reward > torch.quantile(real, 0.9)).float().mean())


def diagnose(run: str | Path, seed: int = 0, loaded: tuple[Agent, str] | None = None
             ) -> list[dict[str, float | str]]:
    """One row per buffer of the run in `run` (a run folder's checkpoint.pt or a checkpoint
    file, or `loaded`, what `load_agent(run)` returned to a caller that has it; the same rows for
    the same `seed`): `buffer`, `size`,
    `reward_mean`, `reward_std`, `reward_scale` (mean |r| / (1 - gamma): the size of a return
    those rewards make), `top_rewards` (share of the rewards above the 90th percentile of all
    D_env's: about 0.1 for D_env, what share of the best real steps a model buffer holds),
    `q` (mean min_j Q_j(s, a~pi(s))), `q_next_minus_q` (mean of
    min_j Qbar_j(s', a'~pi(s')) - Q(s, a~pi(s)) over the transitions that do not terminate),
    `q_action_spread` (mean over states of the standard deviation of Q(s, a) over uniform random
    actions), `action_offset` (root mean square of the stored action minus the current policy's
    deterministic action, over the same for the policy's own samples: 1 = the buffer's actions
    spread about the policy as its samples do, below 1 narrower), `at_bound` (share of the
    stored action coordinates within 0.05 of -1 or 1: MPR's weighted mean of clipped noisy
    actions lies inside the bounds where the policy acts at them), `beyond_bound` (share of them
    outside [-1, 1], `at_bound` with margin 0: no env step takes them, the release's MPR
    sequence, clipped at +-1.4, stores them), `terminal` (share of the
    transitions that end their episode), `entropy`
    (-mean log pi(a~|s)), `s'_distance` (median distance of s' to the nearest other D_env state,
    in D_env standard deviations per dimension: for D_env the spacing of real states, for
    D_model how far predictions lie from them), `s'_outside` (share of s' with a coordinate
    outside the range of every state and next state in D_env), and the run's `alpha` and
    `real_ratio`."""
    agent, _ = loaded or load_agent(run)
    sac, rng = agent.sac, np.random.default_rng(seed)
    buffers = {"env": agent.env_buffer}
    model_buffer = getattr(agent, "model_buffer", None)
    if model_buffer is not None and len(model_buffer):
        buffers["model"] = model_buffer
    real = agent.env_buffer.all()
    states = real.obs
    scale = states.std(0).clamp_min(1e-6)
    every = torch.cat([states, real.next_obs])
    low, high = every.min(0).values, every.max(0).values
    reference = states[torch.from_numpy(rng.permutation(len(states))[:BATCH])]
    rows = []
    for name, buffer in buffers.items():
        batch = buffer.sample(min(BATCH, len(buffer)), rng)
        live = batch.done.ravel() == 0  # a terminal s' bootstraps nothing
        with torch.no_grad(), torch.random.fork_rng():
            torch.manual_seed(seed)  # the policy's samples and the random actions
            act, logp = sac.policy(batch.obs)
            offset = action_offset(batch.act, sac.policy(batch.obs, True)[0], act)
            q = sac.q(batch.obs, act).min(0).values
            next_act, _ = sac.policy(batch.next_obs)
            q_next = sac.q_target(batch.next_obs, next_act).min(0).values
            obs = batch.obs[:SPREAD_STATES].repeat_interleave(ACTIONS, 0)
            random_act = torch.rand(len(obs), act.shape[1]) * 2.0 - 1.0
            spread = sac.q(obs, random_act).min(0).values.view(-1, ACTIONS).std(1)
            distance = nearest_distance(batch.next_obs, reference, scale)
            outside = ((batch.next_obs < low) | (batch.next_obs > high)).any(1)
        reward = batch.rew.ravel()
        rows.append({
            "run": str(run), "buffer": f"D_{name}", "size": len(buffer),
            "alpha": sac.alpha, "real_ratio": float(getattr(agent, "real_ratio", 1.0)),
            "reward_mean": float(reward.mean()), "reward_std": float(reward.std()),
            "reward_scale": float(reward.abs().mean()) / (1.0 - sac.cfg.gamma),
            "top_rewards": top_rewards(reward, real.rew.ravel()),
            "q": float(q.mean()), "q_next_minus_q": float((q_next - q)[live].mean()),
            "q_action_spread": float(spread.mean()), "action_offset": offset,
            "at_bound": at_bound(batch.act), "beyond_bound": at_bound(batch.act, 0.0),
            "terminal": float(batch.done.float().mean()),
            "entropy": float(-logp.mean()),
            "s'_distance": float(distance.median()), "s'_outside": float(outside.float().mean())})
    return rows


def soft_returns(rew: np.ndarray, logp: np.ndarray, done: np.ndarray, gamma: float,
                 alpha: float) -> np.ndarray:
    """[T] what SAC's Q(s_t, a_t) estimates, from one trajectory's rewards `rew` [T], the
    log-probabilities log pi(a_t|s_t) [T] of its actions and `done` [T] (1 on a terminal step):
    G_t = r_t + gamma (1 - d_t) (G_{t+1} - alpha log pi(a_{t+1}|s_{t+1})), G_T = 0 (a truncated
    trajectory: G_t is then short by gamma^(T - t) times a return)."""
    out, after = np.zeros(len(rew)), 0.0
    for t in reversed(range(len(rew))):
        out[t] = rew[t] + gamma * (1.0 - done[t]) * after
        after = out[t] - alpha * logp[t]
    return out


def value_error(run: str | Path, episodes: int = VALUE_EPISODES, tail: int = VALUE_TAIL,
                seed: int = 0, loaded: tuple[Agent, str] | None = None
                ) -> dict[str, float | str]:
    """The critic against what it estimates, in the real task: `episodes` episodes of the
    policy's samples a ~ pi(s) from reset(seed + i), each run `tail` steps past the task's time
    limit (the critic bootstraps at a time limit, so its Q is the value of going on), and at
    every step before the time limit min_j Q_j(s_t, a_t) against the soft return G_t that
    follows (`soft_returns`). Returns `states`, the run's `alpha`, `q` and `soft_return` (means),
    `q_error` (mean Q - G) with `q_error_ci` (the half width of its 95 % interval over the
    episodes' means), `relative_error` and `error_std` (the mean and standard deviation of Q - G
    over mean |G|: REDQ's normalised bias and its spread). `loaded` as for `diagnose`."""
    import gymnasium as gym

    from mopac_core.envs import make_env
    from mopac_study.study import ci95

    agent, env_id = loaded or load_agent(run)  # (registers the task: its time limit is in the spec)
    sac = agent.sac
    limit = gym.spec(env_id).max_episode_steps
    env = make_env(env_id, max_episode_steps=limit + tail)
    errors, returns = [], []
    with torch.no_grad(), torch.random.fork_rng():
        torch.manual_seed(seed)
        for episode in range(episodes):
            obs, _ = env.reset(seed=seed + episode)
            states, acts, rew, logp, ends, done = [], [], [], [], [], False
            while not done:
                o = torch.as_tensor(obs, dtype=torch.float32)[None]
                act, log_prob = sac.policy(o)
                obs, r, terminated, truncated, _ = env.step(act[0].numpy())
                states.append(o), acts.append(act), rew.append(r)
                logp.append(float(log_prob)), ends.append(float(terminated))
                done = terminated or truncated
            q = sac.q(torch.cat(states[:limit]), torch.cat(acts[:limit])).min(0).values.numpy()
            g = soft_returns(np.asarray(rew), np.asarray(logp), np.asarray(ends), sac.cfg.gamma,
                             sac.alpha)[:limit]
            errors.append(q - g)
            returns.append(g)
    env.close()
    error, ret = np.concatenate(errors), np.concatenate(returns)
    scale = float(np.abs(ret).mean())
    return {"run": str(run), "states": float(len(error)), "alpha": sac.alpha,
            "q": float((error + ret).mean()), "soft_return": float(ret.mean()),
            "q_error": float(error.mean()), "q_error_ci": ci95([e.mean() for e in errors])[1],
            "relative_error": float(error.mean()) / scale,
            "error_std": float(error.std()) / scale}


COLUMNS = ("buffer", "size", "alpha", "real_ratio", "reward_mean", "reward_std", "reward_scale",
           "top_rewards", "q", "q_next_minus_q", "q_action_spread", "action_offset", "at_bound",
           "beyond_bound", "terminal", "entropy", "s'_distance", "s'_outside")


VALUE_COLUMNS = ("states", "alpha", "q", "soft_return", "q_error", "q_error_ci", "relative_error",
                 "error_std")


def table(rows: Sequence[dict[str, float | str]], columns: Sequence[str] = COLUMNS) -> str:
    """The rows (of `diagnose`, or of `value_error` with VALUE_COLUMNS) as a Markdown table, one
    line per row."""
    lines = ["| run | " + " | ".join(columns) + " |", "|" + "---|" * (len(columns) + 1)]
    for r in rows:
        cells = [f"{r[c]:.3f}" if isinstance(r[c], float) else str(r[c]) for c in columns]
        lines.append(f"| {r['run']} | " + " | ".join(cells) + " |")
    return "\n".join(lines)
