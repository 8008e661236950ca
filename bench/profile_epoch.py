"""Where the wall time of one training epoch goes (MoPAC on OpenHandValve-v0 by default).

Trains through the random warm-up and `--warm-epochs` epochs untimed, then times one epoch
(`epoch_length` env steps, its model fit, rollouts, SAC updates and end-of-epoch evaluation)
with time.perf_counter around the agent's phases, by wrapping the methods of this trainer's
objects (mopac_core itself is unchanged):

    model training   agent._fit_model         (ensemble fit on D_env)
    MPR / rollouts   agent._rollout           (MoPAC: model predictive rollouts; MBPO: branched)
      of which model   model_env.step, policy   policy forward, value   V-bar terminal
    SAC updates      agent.sac.update         (gradient steps)
    SAC batches      agent._batch             (sampling D_env u D_model)
    acting / env     trainer._env_step        (policy action, env.step, D_env insert)
    evaluation       trainer.evaluate         (deterministic episodes at the epoch end)
    checkpoint       trainer.folder.save

Run: nice -n 10 .venv/bin/python bench/profile_epoch.py [--set key=value ...] [--json FILE]
"""

from __future__ import annotations

import argparse
import functools
import json
import tempfile
import time
from collections import defaultdict

from mopac_core.config import apply_override, preset
from mopac_core.trainer import TrainConfig, Trainer

TOP = ("model training", "MPR / rollouts", "SAC updates", "SAC batches", "acting / env",
       "evaluation", "checkpoint")


class PhaseTimer:
    """Accumulates perf_counter seconds per phase; `inside` phases count only within another."""

    def __init__(self):
        self.seconds: dict[str, float] = defaultdict(float)
        self.calls: dict[str, int] = defaultdict(int)
        self.active: list[str] = []
        self.enabled = False

    def wrap(self, obj, attr: str, phase: str, inside: str | None = None) -> None:
        method = getattr(obj, attr)

        @functools.wraps(method)
        def timed(*args, **kwargs):
            if not self.enabled or (inside is not None and inside not in self.active):
                return method(*args, **kwargs)
            self.active.append(phase)
            start = time.perf_counter()
            try:
                return method(*args, **kwargs)
            finally:
                self.seconds[phase] += time.perf_counter() - start
                self.calls[phase] += 1
                self.active.pop()

        setattr(obj, attr, timed)


def profile(env: str, algo: str, seed: int, overrides: list[str], warm_epochs: int,
            eval_episodes: int) -> dict:
    agent_cfg = preset(env, algo)
    for assignment in overrides:
        apply_override(agent_cfg, assignment)
    with tempfile.TemporaryDirectory() as out:
        start_steps = agent_cfg.random_steps + warm_epochs * agent_cfg.epoch_length
        start_steps = -(-start_steps // agent_cfg.epoch_length) * agent_cfg.epoch_length
        cfg = TrainConfig(env=env, algo=algo, steps=start_steps, seed=seed, out=out,
                          eval_episodes=eval_episodes)
        trainer = Trainer(cfg, agent_cfg, quiet=True)
        timer = PhaseTimer()
        agent = trainer.agent
        if hasattr(agent, "model"):
            timer.wrap(agent, "_fit_model", "model training")
        if hasattr(agent, "_rollout"):
            timer.wrap(agent, "_rollout", "MPR / rollouts")
            timer.wrap(agent.model_env, "step", "  of which model", inside="MPR / rollouts")
            timer.wrap(agent.sac, "terminal_value", "  of which value", inside="MPR / rollouts")
            timer.wrap(agent.sac.policy, "forward", "  of which policy",
                       inside="MPR / rollouts")
        if hasattr(agent, "sac"):
            timer.wrap(agent.sac, "update", "SAC updates")
            timer.wrap(agent, "_batch", "SAC batches")
        timer.wrap(trainer, "_env_step", "acting / env")
        timer.wrap(trainer, "evaluate", "evaluation")
        timer.wrap(trainer.folder, "save", "checkpoint")
        warm_start = time.perf_counter()
        trainer.run()
        warm = time.perf_counter() - warm_start
        trainer.cfg.steps = start_steps + agent_cfg.epoch_length
        timer.enabled = True
        start = time.perf_counter()
        row = trainer.run()
        total = time.perf_counter() - start
    phases = {p: timer.seconds.get(p, 0.0) for p in TOP}
    phases["other"] = total - sum(phases.values())
    sub = {p: s for p, s in timer.seconds.items() if p.startswith("  ")}
    return {"env": env, "algo": algo, "overrides": overrides, "epoch_steps":
            [start_steps, start_steps + agent_cfg.epoch_length],
            "horizon": row.get("rollout/horizon"), "warm_up_s": warm, "epoch_s": total,
            "phases_s": phases, "mpr_parts_s": sub, "calls": dict(timer.calls),
            "mpr_improvement": row.get("mpr/improvement")}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="OpenHandValve-v0")
    parser.add_argument("--algo", default="mopac")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--warm-epochs", type=int, default=1,
                        help="training epochs after the warm-up before the timed one")
    parser.add_argument("--eval-episodes", type=int, default=5)
    parser.add_argument("--json", default=None, help="also write the figures to this file")
    args = parser.parse_args()
    result = profile(args.env, args.algo, args.seed, args.set, args.warm_epochs,
                     args.eval_episodes)
    total = result["epoch_s"]
    lo, hi = result["epoch_steps"]
    print(f"{args.algo} on {args.env}, env steps {lo}->{hi}, horizon {result['horizon']}, "
          f"settings {args.set or 'preset'}: epoch {total:.1f} s "
          f"(warm-up before it {result['warm_up_s']:.1f} s)")
    for phase, seconds in [*result["phases_s"].items(), *result["mpr_parts_s"].items()]:
        calls = result["calls"].get(phase, "")
        print(f"  {phase:<20} {seconds:8.2f} s  {100 * seconds / total:5.1f} %  {calls} calls")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(result, f, indent=2)


if __name__ == "__main__":
    main()
