"""Model predictive rollouts (MPR), Alg. 2 of the MoPAC paper, vectorised over start states and
samples.

For each start state s_0 (one random elite member f per start state):
    for i = 1..K, t = 0..H-1:   a_t^i ~ pi(s_t^i),  u_t^i = clip(a_t^i + n_t^i, -1, 1),
                                n_t^i ~ N(0, sigma^2),  s_{t+1}^i = f(s_t^i, u_t^i)
    R^i   = sum_t gamma^t alive_t^i r(s_t^i, u_t^i) + gamma^H alive_H^i Vbar(s_H^i)
    w^i   = exp((R^i - max_j R^j) / lambda) / eta                  (= exp(-(C^i - min C)/lambda))
            (lambda in reward units, the paper's; or, with `relative_temperature`, in units of the
             std of R over the K samples of that start state, so it does not depend on the task's
             reward scale)
    a_MPR = sum_i w^i u^i                                           (weighted mean, [H, a])
            (or, with `mean_before_clip`, clip(sum_i w^i (a_t^i + n_t^i), -1, 1): Alg. 2's
             a + sum_i w^i n^i, clipped once, so a policy acting at a bound keeps it)
and a_MPR is replayed from s_0 through f; those transitions (up to a termination) go to D_model.
`alive` is 0 after a sample's model state terminated: no reward and no value terminal after it.
The weighted mean of in-bound actions is in bounds, so the stored actions are the env's actions.
With `release_replay` the sequence is the authors' release's instead (dnandha/mopac,
`_rollout_model`): sample 0's noisy actions plus the weighted noise, a_t = clip(u_t^0 +
sum_i w^i n_t^i, +-RELEASE_CLIP), the samples too clipped at +-RELEASE_CLIP.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch

from mopac_core.model_rollout import ModelEnv, Rollout
from mopac_core.networks import TanhGaussianPolicy

ValueFn = Callable[[torch.Tensor], torch.Tensor]
ActFn = Callable[[int, torch.Tensor], torch.Tensor]
RELEASE_CLIP = 1.4
"""the action bound of the release's samples and stored sequences (`uclip`), outside the env's
[-1, 1]"""


@dataclass
class MPRConfig:
    enabled: bool = True
    """False = the ablation without MPR: from the same start states, with the same member per
    start state and horizon, replay the policy's own actions a_t ~ pi(s_t) (no samples, no
    noise, no weighting) and store those transitions"""
    num_samples: int = 100
    """K, noisy action sequences per start state"""
    noise_std: float = 0.5
    """sigma of the exploration noise added to the policy's actions"""
    temperature: float = 1.0
    """lambda of the importance weights; -> 0 picks the best sample"""
    relative_temperature: bool = False
    """lambda in units of the std of the K sample returns of each start state instead of in
    return units (the paper's lambda = 1 was set for locomotion rewards; on the hand tasks the
    K returns differ by ~0.2-1 and lambda = 1 makes the weights nearly uniform)"""
    feedback: bool = False
    """replay closed loop instead of Alg. 2's open-loop a_MPR: at each replay state s_t the
    policy's deterministic action mu(s_t) plus the weighted mean of the samples' deviations
    u_t^i - mu(s_t^i) from their own deterministic actions (MPPI around the policy), so the
    weighted actions are applied relative to the states they were taken at"""
    release_replay: bool = False
    """store the release's sequence: sample 0's noisy actions plus the weighted mean of the
    samples' noise, actions clipped at +-RELEASE_CLIP (samples too), so D_model holds actions
    noisier than the policy's and outside the env's bounds; Alg. 2 as read here is the weighted
    mean of the executed actions"""
    mean_before_clip: bool = False
    """store the weighted mean of the unclipped noisy actions a + n, clipped once, instead of the
    weighted mean of the executed (each clipped) actions: where the policy acts at a bound the
    mean of clipped noisy actions lies inside it (0.80 at a bound, sigma 0.5, uniform weights),
    so without this D_model holds no action at the bounds; the samples are executed clipped
    either way"""
    mean_model: bool = False
    """evaluate the samples and replay a_MPR with each member's mean prediction, so the weights
    rank actions rather than the model's sampling noise, which the replay would not draw again"""
    bf16: bool | str = False
    """run model, policy and value in bfloat16 (CPU autocast), everything kept and stored in
    float32; "auto": bfloat16 only where the CPU has it natively (AMX or AVX512-BF16:
    `device.mpr_precision`). AMX made the rollouts ~2x faster on a Xeon that has it; emulated, a
    bfloat16 step was ~27x slower (docs/benchmarks/study.md). Off by default: on the valve
    bfloat16 MoPAC ended behind float32 on 3 of 3 seeds (8.8 against 10.1 rad per episode)"""
    chunk: int = 250
    """start states evaluated per batched pass (chunk * K rows; ~250 keeps the activations in
    the allocator's cache instead of fresh pages, measured fastest in bench/bench_model.py)"""


def importance_weights(returns: torch.Tensor, temperature: float,
                       relative: bool = False) -> torch.Tensor:
    """returns [..., K] -> weights [..., K] summing to 1 over the last axis; `relative` scales the
    temperature by the std of the returns over K (a start state whose K returns are all equal
    gets uniform weights)."""
    if temperature <= 0:
        return torch.nn.functional.one_hot(returns.argmax(-1), returns.shape[-1]).to(returns)
    scale = temperature
    if relative:
        scale = temperature * returns.std(-1, keepdim=True).clamp_min(1e-6)
    return torch.softmax((returns - returns.amax(-1, keepdim=True)) / scale, dim=-1)


def discounted_return(model_env: ModelEnv, obs: torch.Tensor, members: torch.Tensor,
                      horizon: int, gamma: float, value: ValueFn | None, act_fn: ActFn,
                      deterministic: bool = False):
    """Roll states obs [B, o] through the model for `horizon` steps with act_fn(t, s) -> [B, a]
    (each member's mean prediction if `deterministic`), masking rows after they terminate.
    Returns the discounted return [B] (plus the value terminal if `value` is given), the
    executed actions [H, B, a] and the per-step transitions for `Rollout.collect`."""
    ret = torch.zeros(len(obs))
    alive = torch.ones(len(obs), dtype=torch.bool)
    executed, steps, discount = [], [], 1.0
    for t in range(horizon):  # (float(): results stay float32 under a bf16 autocast)
        act = act_fn(t, obs).float()
        rew, next_obs, done = model_env.step(obs, act, members, deterministic)
        rew, next_obs = rew.float(), next_obs.float()
        ret += discount * alive * rew
        steps.append((obs, act, rew, next_obs, done, alive))
        executed.append(act)
        alive = alive & ~done
        discount *= gamma
        obs = next_obs
    if value is not None:
        ret += discount * alive * value(obs).float()
    return ret, torch.stack(executed), steps


@torch.no_grad()
def optimised_sequence(model_env: ModelEnv, policy: TanhGaussianPolicy, value: ValueFn,
                       s0: torch.Tensor, members: torch.Tensor, horizon: int, gamma: float,
                       cfg: MPRConfig) -> tuple[ActFn, torch.Tensor, torch.Tensor]:
    """K noisy samples from each start state s0 [n, o] (member `members` [n] each) and their
    importance weights. Returns the replay act_fn(t, obs [n, o]) -> [n, a] (Alg. 2's open-loop
    a_MPR, or with `feedback` the weighted deviations around the policy at obs), the sample
    returns [n, K] and the weights [n, K]. The replay may be run in the model or, for a check,
    in the real environment from the same start states."""
    if sum((cfg.feedback, cfg.release_replay, cfg.mean_before_clip)) > 1:
        raise ValueError("mpr.feedback, mpr.release_replay and mpr.mean_before_clip are "
                         "different replays: choose one")
    n, k, act_dim = len(s0), cfg.num_samples, policy.act_dim
    bound = RELEASE_CLIP if cfg.release_replay else 1.0
    deviations: list[torch.Tensor] = []  # with feedback: u_t - mu(s_t) per sample, per step
    noises: list[torch.Tensor] = []  # with release_replay: n_t per sample, per step
    unclipped: list[torch.Tensor] = []  # with mean_before_clip: a_t + n_t per sample, per step

    def noisy_policy(t: int, obs: torch.Tensor) -> torch.Tensor:
        act, _ = policy(obs)
        noise = cfg.noise_std * torch.randn_like(act)
        executed = (act + noise).clamp(-bound, bound)
        if cfg.feedback:
            deviations.append(executed - policy(obs, True)[0])
        if cfg.release_replay:
            noises.append(noise)
        if cfg.mean_before_clip:
            unclipped.append(act + noise)
        return executed

    with torch.autocast("cpu", dtype=torch.bfloat16, enabled=cfg.bf16):
        sample_ret, executed, _ = discounted_return(
            model_env, s0.repeat_interleave(k, 0), members.repeat_interleave(k), horizon,
            gamma, value, noisy_policy, cfg.mean_model)
    w = importance_weights(sample_ret.view(n, k), cfg.temperature, cfg.relative_temperature)
    if cfg.feedback:
        shift = torch.einsum("nk,tnka->tna", w, torch.stack(deviations).view(
            horizon, n, k, act_dim))

        def replay(t: int, obs: torch.Tensor) -> torch.Tensor:
            return (policy(obs, True)[0] + shift[t]).clamp(-1.0, 1.0)
    elif cfg.release_replay:
        first = executed.view(horizon, n, k, act_dim)[:, :, 0]
        sequence = (first + torch.einsum("nk,tnka->tna", w, torch.stack(noises).view(
            horizon, n, k, act_dim).float())).clamp(-RELEASE_CLIP, RELEASE_CLIP)

        def replay(t: int, obs: torch.Tensor) -> torch.Tensor:
            return sequence[t]
    else:
        actions = torch.stack(unclipped).float() if cfg.mean_before_clip else executed
        a_mpr = torch.einsum("nk,tnka->tna", w, actions.view(horizon, n, k, act_dim))
        if cfg.mean_before_clip:  # executed actions are in bounds, so is their mean
            a_mpr = a_mpr.clamp(-1.0, 1.0)

        def replay(t: int, obs: torch.Tensor) -> torch.Tensor:
            return a_mpr[t]
    return replay, sample_ret.view(n, k), w


@torch.no_grad()
def model_predictive_rollouts(model_env: ModelEnv, policy: TanhGaussianPolicy, value: ValueFn,
                              start_obs: torch.Tensor, horizon: int, gamma: float,
                              cfg: MPRConfig) -> tuple[Rollout, dict[str, float]]:
    """Run MPR from every start state [N, o]; return the optimised transitions and stats
    (`mpr/return` of the optimised sequences, `mpr/sample_return` mean over samples,
    `mpr/improvement` their difference, `mpr/weight_max` mean of the largest weight; with MPR
    off only `mpr/return`, of the policy's own sequences). The improvement is the sum of
    `mpr/selection_gain` (weighted mean of the sample returns minus their plain mean, >= 0: what
    the weights promise) and `mpr/replay_loss` (the replay's return minus that weighted mean:
    what replaying the weighted actions through the model keeps of it)."""

    def own_policy(t: int, obs: torch.Tensor) -> torch.Tensor:
        return policy(obs)[0]

    steps, stats = [], {"mpr/return": 0.0, "mpr/sample_return": 0.0, "mpr/weight_max": 0.0,
                        "mpr/weighted_sample_return": 0.0}
    bf16 = torch.autocast("cpu", dtype=torch.bfloat16, enabled=cfg.bf16)
    for s0 in start_obs.split(cfg.chunk):
        members = model_env.model.random_elites(len(s0))
        if cfg.enabled:
            replay, sample_ret, w = optimised_sequence(model_env, policy, value, s0, members,
                                                       horizon, gamma, cfg)
            stats["mpr/sample_return"] += sample_ret.sum().item() / cfg.num_samples
            stats["mpr/weight_max"] += w.amax(-1).sum().item()
            stats["mpr/weighted_sample_return"] += (w * sample_ret).sum().item()
        else:
            replay = own_policy
        with bf16:
            ret, _, chunk_steps = discounted_return(model_env, s0, members, horizon, gamma,
                                                    value, replay, cfg.mean_model)
        steps += chunk_steps
        stats["mpr/return"] += ret.sum().item()
    stats = {key: v / len(start_obs) for key, v in stats.items()}
    if not cfg.enabled:
        return Rollout.collect(steps), {"mpr/return": stats["mpr/return"]}
    stats["mpr/improvement"] = stats["mpr/return"] - stats["mpr/sample_return"]
    weighted = stats.pop("mpr/weighted_sample_return")
    stats["mpr/selection_gain"] = weighted - stats["mpr/sample_return"]
    stats["mpr/replay_loss"] = stats["mpr/return"] - weighted
    return Rollout.collect(steps), stats
