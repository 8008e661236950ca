"""The whole sim graph over real DDS: sim node + environment node + learner node learn valve
rotation, faster than real time, and beat a random policy by a clear margin."""

from __future__ import annotations

import csv

import numpy as np

from mopac_core.envs import make_env
from tests.ros_helpers import NodeProcess, wait_until

# Short-budget MoPAC: the paper's robot settings (50-step episodes, 5 per epoch, MPR horizon
# 2 -> 5) with fewer gradient steps and start states so that 6 epochs fit the CI budget.
EPOCHS = 6
LEARNER = {"algo": "mopac", "task": "OpenHandValve-v0", "epochs": EPOCHS, "seed": 1,
           "use_sim_time": True, "plot": True,
           "overrides": ["updates_per_step=10", "rollout_start_states=2000"]}
SIM = {"render": False, "real_time_factor": 2.0, "joint_state_rate": 50.0, "seed": 1}
ENV = {"use_sim_time": True, "episodes_per_epoch": 5, "eval_episodes": 2}


def random_returns(episodes: int = 30, seed: int = 0) -> np.ndarray:
    """Valve rotation (rad per 50-step episode) of uniformly random actions, same task code."""
    env = make_env("OpenHandValve-v0")
    rng = np.random.default_rng(seed)
    returns = []
    env.reset(seed=seed)
    for _ in range(episodes):
        env.reset()
        total, done = 0.0, False
        while not done:
            _, rew, term, trunc, _ = env.step(rng.uniform(-1, 1, 4).astype(np.float32))
            total += rew
            done = term or trunc
        returns.append(total)
    return np.array(returns)


def test_sim_graph_learns_valve_rotation(ros_domain_id, tmp_path):
    run = tmp_path / "run"
    sim = NodeProcess("mopac_ros.sim", ros_domain_id, SIM)
    env = NodeProcess("mopac_ros.env", ros_domain_id, ENV)
    learner = NodeProcess("mopac_ros.learner", ros_domain_id, {**LEARNER, "run_dir": str(run)})
    with sim, env, learner:
        wait_until(lambda: not learner.alive(), 1500, interval=1.0,
                   what=f"{EPOCHS} epochs\n--- env\n{env.output()[-3000:]}\n--- learner\n"
                        f"{learner.output()[-3000:]}")
        assert learner.proc.returncode == 0, learner.output()
    with (run / "progress.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == EPOCHS
    assert (run / "learning_curve.png").stat().st_size > 10_000
    assert (run / "checkpoint.pt").exists()
    learned = np.mean([float(r["eval/return"]) for r in rows[-2:]])
    baseline = random_returns()
    margin = baseline.mean() + 2.0 * baseline.std()
    print(f"random {baseline.mean():.2f} +- {baseline.std():.2f} rad, learned {learned:.2f} rad; "
          "per epoch: " + ", ".join(r["eval/return"][:5] for r in rows))
    assert learned > margin, (learned, baseline.mean(), baseline.std())
