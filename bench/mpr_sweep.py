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
    own      `mpr` minus the return of those samples: whether what MPR stores beats what
             MPR-off would store from the same start states, in the same model
each with Alg. 2's open-loop replay of a_MPR and with `mpr.feedback` (the weighted deviations
applied around the policy at the replay's own states), or with `--replays unclipped`
`mpr.mean_before_clip` (the weighted mean of the unclipped noisy actions, clipped once) or
`--replays release` `mpr.release_replay` (the authors' release: sample 0's noisy actions plus the
weighted mean of the noise, clipped at +-1.4);
`at_bound` is the share of the replayed action coordinates within 0.05 of a bound.
and the spread of the sample returns within a start state (std over K, mean over N) against
which lambda should be set, and the largest weight (1/K = uniform, 1 = argmax). An MPR-off
run's checkpoint works too (MPR is switched on for the sweep). MPR runs in float32 whatever the
run trained with, unless --bf16.

--real replays the same sequences in the real MuJoCo task from the same start states, with the
value terminal at the real end state: `real` is a_MPR's return there, `real-policy` its lead over
the policy's own samples there (with the half-width of its 95 % interval over the start
states, paired by start state). It says whether what MPR selects is better for real or only in
the model. From D_env's start states (the default) the simulator's state is set from the
observation: tasks whose observation is qpos without its first coordinate, then qvel, as Hopper,
Walker2d and HalfCheetah by default (Hopper's observation clips the velocities to +-10, so a rare
start state is set with a clipped velocity). The hand tasks' state (contacts, the task's memory,
randomised parameters) is not in the observation: with --start visited the start states are the
ones the checkpoint's policy visits (its samples a ~ pi(s), fresh episodes from reset(--seed)),
each kept whole, so every sequence replayed from one also meets the same sensor noise.

Run: nice -n 10 .venv/bin/python bench/mpr_sweep.py RUN_DIR [--start-states 1000] [--horizon 5]
     [--real] [--start visited]
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools

import gymnasium as gym
import numpy as np
import torch

from mopac_core.envs import env_state, make_env, restore_env_state
from mopac_core.mpr import discounted_return, optimised_sequence
from mopac_core.trainer import load_agent
from mopac_study.critic import at_bound
from mopac_study.study import ci95

REPLAYS = {"open": "", "feedback": "feedback", "unclipped": "mean_before_clip",
           "release": "release_replay"}
"""--replays names -> the MPRConfig flag each sets (open, Alg. 2's a_MPR: none)"""


class RealTask:
    """The Gymnasium MuJoCo task itself, stepped from model start states: each row's whole env
    state (`mopac_core.envs.env_state`: physics, RNG, the task's memory) is kept between steps,
    so a batch of rows advances in lockstep and every sequence replayed from one row meets the
    same sensor noise and randomised parameters."""

    def __init__(self, env: gym.Env, states: list[dict]):
        self.env, self.states = env, states

    @classmethod
    def from_observations(cls, env_id: str, start: torch.Tensor) -> RealTask:
        """Rows set from observations [N, o] that are qpos without its first coordinate, then
        qvel (Hopper, Walker2d, HalfCheetah)."""
        env = make_env(env_id)
        env.reset(seed=0)
        base = env.unwrapped
        nq = base.model.nq
        if start.shape[1] != nq - 1 + base.model.nv or not hasattr(base, "set_state"):
            raise SystemExit(f"--real: {env_id}'s observation is not qpos[1:] + qvel, so its "
                             "state cannot be set from an observation: use --start visited")
        states = []
        for o in start.double().numpy():
            base.set_state(np.concatenate([[0.0], o[:nq - 1]]), o[nq - 1:])
            states.append(env_state(env))
        return cls(env, states)

    @classmethod
    @torch.no_grad()
    def visited(cls, env_id: str, policy, n: int, seed: int) -> tuple[RealTask, torch.Tensor]:
        """The first n states the policy's samples a ~ pi(s) visit in the task from
        reset(seed) on (a new episode after each end), and their observations [n, o]."""
        env = make_env(env_id)
        obs, _ = env.reset(seed=seed)
        states, start = [], []
        while len(states) < n:
            states.append(env_state(env))
            start.append(obs)
            act = policy(torch.as_tensor(obs, dtype=torch.float32)[None], False)[0][0]
            obs, _, terminated, truncated, _ = env.step(act.double().numpy())
            if terminated or truncated:
                obs, _ = env.reset()
        return cls(env, states), torch.as_tensor(np.array(start), dtype=torch.float32)

    @torch.no_grad()
    def discounted_return(self, start: torch.Tensor, horizon: int, gamma: float, value,
                          act_fn) -> torch.Tensor:
        """Per row (start states [N, o]) sum_t gamma^t r_t + gamma^H V(s_H) [N] (no reward or
        value after a termination), with act_fn(t, obs [N, o]) -> [N, a] acting on the real
        states."""
        states = list(self.states)
        obs, ret = start.clone(), torch.zeros(len(start))
        alive, discount = torch.ones(len(start), dtype=torch.bool), 1.0
        for t in range(horizon):
            act = act_fn(t, obs).double().numpy()
            for i in alive.nonzero().flatten().tolist():
                restore_env_state(self.env, states[i])
                o, r, terminated, _, _ = self.env.step(act[i])
                states[i] = env_state(self.env)
                obs[i] = torch.as_tensor(o, dtype=torch.float32)
                ret[i] += discount * r
                alive[i] = not terminated
            discount *= gamma
        return ret + discount * alive * value(obs)


@torch.no_grad()
def policy_return(model_env, policy, value, start, horizon, gamma, mean_model: bool,
                  deterministic: bool, real: RealTask | None
                  ) -> tuple[float, torch.Tensor | None]:
    """Mean return of the policy's own closed-loop rollout, its deterministic action or its
    samples a ~ pi(s) (what MPR-off stores): the mean in the model and (with `real`) the
    return of each start state [N] in the task."""
    def act(t: int, obs: torch.Tensor) -> torch.Tensor:
        return policy(obs, deterministic)[0]

    members = model_env.model.random_elites(len(start))
    ret, _, _ = discounted_return(model_env, start, members, horizon, gamma, value, act,
                                  mean_model)
    return float(ret.mean()), (real.discounted_return(start, horizon, gamma, value, act)
                               if real else None)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run", help="run folder (its checkpoint.pt) or a checkpoint file, e.g. "
                        "RUN/checkpoint_2500.pt (only read)")
    parser.add_argument("--start-states", type=int, default=1000)
    parser.add_argument("--horizon", type=int, default=5)
    parser.add_argument("--temperatures", default="1,0.3,0.1,0.03,0.01,0")
    parser.add_argument("--noise", default="0.5,0.2,0.1")
    parser.add_argument("--relative", action="store_true",
                        help="lambda in std units of the K returns (mpr.relative_temperature)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--replays", default="open,feedback",
                        help="comma list of " + ", ".join(
                            f"{name} (mpr.{flag})" if flag else f"{name} (Alg. 2's a_MPR)"
                            for name, flag in REPLAYS.items()))
    parser.add_argument("--real", action="store_true",
                        help="also replay every sequence in the real MuJoCo task")
    parser.add_argument("--start", choices=("buffer", "visited"), default="buffer",
                        help="start states drawn from D_env (default), or the states the "
                        "checkpoint's policy visits in the task from reset(--seed) on (the only "
                        "way --real can start the hand tasks, whose state is not in the "
                        "observation)")
    parser.add_argument("--bf16", action="store_true",
                        help="MPR under bfloat16 autocast (mpr.bf16; default float32)")
    args = parser.parse_args()
    unknown = set(args.replays.split(",")) - REPLAYS.keys()
    if unknown:
        parser.error(f"--replays: unknown {', '.join(sorted(unknown))} ({', '.join(REPLAYS)})")

    agent, env_id = load_agent(args.run)
    cfg = agent.cfg
    torch.manual_seed(args.seed)
    gamma, policy, value = cfg.sac.gamma, agent.sac.policy, agent.sac.terminal_value
    visited = None
    if args.start == "visited":
        visited, start = RealTask.visited(env_id, policy, args.start_states, args.seed)
        origin = "visited by the policy"
    else:
        start = agent.env_buffer.sample(args.start_states, np.random.default_rng(args.seed)).obs
        origin = "of D_env"
    real = None
    if args.real:
        real = visited if visited is not None else RealTask.from_observations(env_id, start)
    print(f"{args.run}: {env_id}, {agent.env_steps} env steps, horizon {args.horizon}, "
          f"{args.start_states} start states ({origin}), K {cfg.mpr.num_samples}, MPR in "
          f"{'bfloat16' if args.bf16 else 'float32'}")
    model_env = agent.model_env
    for label, mean_model in (("sampled model", False), ("mean model", True)):
        torch.manual_seed(args.seed)
        pol, pol_real = policy_return(model_env, policy, value, start, args.horizon, gamma,
                                      mean_model, True, real)
        torch.manual_seed(args.seed)
        sampled, sampled_real = policy_return(model_env, policy, value, start, args.horizon,
                                              gamma, mean_model, False, real)
        print(f"\n{label}: deterministic policy return {pol:.3f}, the policy's samples "
              f"(MPR-off's rollout) {sampled:.3f}"
              + (f"; in the real task {pol_real.mean():.3f} and {sampled_real.mean():.3f}"
                 if real else ""))
        print("  replay    sigma  lambda  spread(R)  w_max  sample    mpr   mpr-sample"
              "    gain  replay  mpr-policy   own  at_bound"
              + ("     real  real-policy (95 % CI, paired)" if real else ""))
        for replay, sigma, lam in itertools.product(args.replays.split(","),
                                                    map(float, args.noise.split(",")),
                                                    map(float, args.temperatures.split(","))):
            flags = {flag: flag == REPLAYS[replay] for flag in REPLAYS.values() if flag}
            mpr_cfg = dataclasses.replace(cfg.mpr, enabled=True, noise_std=sigma,
                                          temperature=lam, relative_temperature=args.relative,
                                          mean_model=mean_model, bf16=args.bf16, **flags)
            torch.manual_seed(args.seed)
            members = model_env.model.random_elites(len(start))
            act, sample_ret, w = optimised_sequence(model_env, policy, value, start, members,
                                                    args.horizon, gamma, mpr_cfg)
            ret, replayed, _ = discounted_return(model_env, start, members, args.horizon,
                                                 gamma, value, act, mean_model)
            sample, mpr = float(sample_ret.mean()), float(ret.mean())
            weighted = float((w * sample_ret).sum(-1).mean())
            spread = sample_ret.std(-1).mean() if sample_ret.shape[-1] > 1 else float("nan")
            line = (f"  {replay:8s}  {sigma:5.2f}  {lam:6.2f}  {spread:9.3f}"
                    f"  {w.amax(-1).mean():5.3f}  {sample:6.3f}  {mpr:6.3f}"
                    f"  {mpr - sample:+10.3f}  {weighted - sample:+6.3f}  {mpr - weighted:+6.3f}"
                    f"  {mpr - pol:+10.3f}  {mpr - sampled:+6.3f}"
                    f"  {at_bound(replayed):8.3f}")
            if real:
                mpr_real = real.discounted_return(start, args.horizon, gamma, value, act)
                lead, half = ci95((mpr_real - sampled_real).tolist())
                line += f"  {mpr_real.mean():7.3f}  {lead:+11.3f} +- {half:.3f}"
            print(line)


if __name__ == "__main__":
    main()
