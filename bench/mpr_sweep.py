"""Why MPR's `mpr/improvement` is negative: MPR from one trained run's checkpoint, swept over
the temperature lambda (in return units, or with --relative in units of the K returns' std) and
noise sigma, with the model's sampling noise on or off (`mpr.mean_model`).

For every setting, from the same N start states of D_env (same elite member per start state):
    sample   mean over the K noisy samples of their return (the logged `mpr/sample_return`)
    mpr      return of the replayed weighted-mean sequence (`mpr/return`)
    gain     weighted mean of the sample returns minus `sample` (`mpr/selection_gain`, >= 0)
    replay   `mpr` minus that weighted mean (`mpr/replay_loss`): what the replay loses
    policy   the deterministic policy, closed loop, same members and value terminal (and,
             in the header, the policy's own samples a ~ pi(s): the rollout MPR-off stores)
each with Alg. 2's open-loop replay of a_MPR and with `mpr.feedback` (the weighted deviations
applied around the policy at the replay's own states).
and the spread of the sample returns within a start state (std over K, mean over N) against
which lambda should be set, and the largest weight (1/K = uniform, 1 = argmax).

Run: nice -n 10 .venv/bin/python bench/mpr_sweep.py RUN_DIR [--start-states 1000] [--horizon 5]
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools

import numpy as np
import torch

from mopac_core import checkpoint
from mopac_core.agents import make_agent
from mopac_core.config import from_dict
from mopac_core.envs import make_env
from mopac_core.mpr import discounted_return, model_predictive_rollouts
from mopac_core.termination import termination_fn


@torch.no_grad()
def sample_spread(model_env, policy, value, start, horizon, gamma, cfg) -> float:
    """Mean over start states of the std over K of the noisy samples' returns."""
    k = cfg.num_samples
    members = model_env.model.random_elites(len(start))

    def noisy(t, obs):
        act, _ = policy(obs)
        return (act + cfg.noise_std * torch.randn_like(act)).clamp(-1.0, 1.0)

    ret, _, _ = discounted_return(model_env, start.repeat_interleave(k, 0),
                                  members.repeat_interleave(k), horizon, gamma, value, noisy,
                                  cfg.mean_model)
    return float(ret.view(len(start), k).std(-1).mean())


@torch.no_grad()
def policy_return(model_env, policy, value, start, horizon, gamma, mean_model: bool,
                  deterministic: bool) -> float:
    """Mean return of the policy's own closed-loop rollout: its deterministic action, or its
    samples a ~ pi(s) (what MPR-off stores)."""
    members = model_env.model.random_elites(len(start))
    ret, _, _ = discounted_return(model_env, start, members, horizon, gamma, value,
                                  lambda t, obs: policy(obs, deterministic)[0], mean_model)
    return float(ret.mean())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run", help="run folder with checkpoint.pt (only read)")
    parser.add_argument("--start-states", type=int, default=1000)
    parser.add_argument("--horizon", type=int, default=5)
    parser.add_argument("--temperatures", default="1,0.3,0.1,0.03,0.01,0")
    parser.add_argument("--noise", default="0.5,0.2,0.1")
    parser.add_argument("--relative", action="store_true",
                        help="lambda in std units of the K returns (mpr.relative_temperature)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--replays", default="open,feedback",
                        help="open (Alg. 2's a_MPR), feedback (mpr.feedback), or both")
    args = parser.parse_args()

    bundle = checkpoint.load(args.run)
    env_id = bundle["config"]["train"]["env"]
    cfg = from_dict(bundle["config"]["agent"])
    env = make_env(env_id)
    agent = make_agent(env.observation_space.shape[0], env.action_space.shape[0], cfg,
                       termination_fn(env_id))
    agent.parts().load_state_dict(bundle["state"]["agent"])
    torch.manual_seed(args.seed)
    start = agent.env_buffer.sample(args.start_states, np.random.default_rng(args.seed)).obs
    gamma, policy, value = cfg.sac.gamma, agent.sac.policy, agent.sac.terminal_value
    print(f"{args.run}: {env_id}, {agent.env_steps} env steps, horizon {args.horizon}, "
          f"{args.start_states} start states, K {cfg.mpr.num_samples}")
    model_env = agent.model_env
    for label, mean_model in (("sampled model", False), ("mean model", True)):
        torch.manual_seed(args.seed)
        pol = policy_return(model_env, policy, value, start, args.horizon, gamma, mean_model,
                            True)
        torch.manual_seed(args.seed)
        sampled = policy_return(model_env, policy, value, start, args.horizon, gamma,
                                mean_model, False)
        print(f"\n{label}: deterministic policy return {pol:.3f}, the policy's samples "
              f"(MPR-off's rollout) {sampled:.3f}")
        print("  replay    sigma  lambda  spread(R)  w_max  sample    mpr   mpr-sample"
              "    gain  replay  mpr-policy")
        for replay, sigma, lam in itertools.product(args.replays.split(","),
                                                    map(float, args.noise.split(",")),
                                                    map(float, args.temperatures.split(","))):
            mpr_cfg = dataclasses.replace(cfg.mpr, enabled=True, noise_std=sigma,
                                          temperature=lam, relative_temperature=args.relative,
                                          mean_model=mean_model, feedback=replay == "feedback")
            torch.manual_seed(args.seed)
            spread = sample_spread(model_env, policy, value, start, args.horizon, gamma,
                                   mpr_cfg)
            torch.manual_seed(args.seed)
            _, stats = model_predictive_rollouts(model_env, policy, value, start, args.horizon,
                                                 gamma, mpr_cfg)
            print(f"  {replay:8s}  {sigma:5.2f}  {lam:6.2f}  {spread:9.3f}"
                  f"  {stats['mpr/weight_max']:5.3f}  {stats['mpr/sample_return']:6.3f}"
                  f"  {stats['mpr/return']:6.3f}  {stats['mpr/improvement']:+10.3f}"
                  f"  {stats['mpr/selection_gain']:+6.3f}  {stats['mpr/replay_loss']:+6.3f}"
                  f"  {stats['mpr/return'] - pol:+10.3f}")


if __name__ == "__main__":
    main()
