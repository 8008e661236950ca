"""Speed of the MuJoCo Model Q sim: physics steps/s, env steps/s (with and without rendering),
frames/s, and the real-time factor the sim node reaches over DDS.

    MUJOCO_GL=egl .venv/bin/python bench/bench_sim.py [--node]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is imported
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import gymnasium as gym
import mujoco

import mopac_ros.sim.gym_envs  # noqa: F401  (registers the env ids)
from mopac_ros.sim.hand_sim import HandSim


def physics_steps_per_second(scene: str, steps: int = 20_000) -> float:
    sim = HandSim(scene, seed=0)
    sim.set_goals([0.3, 1.0, 0.6, 0.6])
    start = time.perf_counter()
    mujoco.mj_step(sim.model, sim.data, nstep=steps)
    return steps / (time.perf_counter() - start)


def env_steps_per_second(env_id: str, steps: int = 1_000, render: bool = False) -> float:
    env = gym.make(env_id, render_mode="rgb_array" if render else None)
    env.reset(seed=0)
    env.action_space.seed(0)
    start = time.perf_counter()
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if render:
            env.render()
        if terminated or truncated:
            env.reset()
    rate = steps / (time.perf_counter() - start)
    env.close()
    return rate


def frames_per_second(width: int, height: int, frames: int = 200) -> float:
    sim = HandSim("gaiting")
    sim.render(width, height)
    start = time.perf_counter()
    for _ in range(frames):
        sim.step(0.02)
        sim.render(width, height)
    return frames / (time.perf_counter() - start)


def node_real_time_factor(render: bool, seconds: float = 8.0, domain: int = 71) -> float:
    from rosgraph_msgs.msg import Clock

    from tests.ros_helpers import NodeProcess, RosProbe, wait_until

    params = {"scene": "gaiting", "render": render, "real_time_factor": 0.0,
              "image_width": 320, "image_height": 240}
    with NodeProcess("mopac_ros.sim", domain, params=params), RosProbe(domain) as probe:
        clock = probe.collect("/clock", Clock)
        wait_until(lambda: len(clock) > 10, 60, what="/clock")
        sim0, wall0 = clock[-1].clock, time.monotonic()
        time.sleep(seconds)
        sim1, wall1 = clock[-1].clock, time.monotonic()
    elapsed = (sim1.sec - sim0.sec) + (sim1.nanosec - sim0.nanosec) * 1e-9
    return elapsed / (wall1 - wall0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--node", action="store_true", help="also measure the sim node over DDS")
    args = parser.parse_args()
    print(f"cores: {os.cpu_count()}, mujoco {mujoco.__version__}")
    for scene in ("valve", "knob", "gaiting"):
        print(f"physics steps/s  {scene:8s} {physics_steps_per_second(scene):9.0f}")
    for env_id in ("OpenHandValve-v0", "OpenHandKnob-v0", "OpenHandGaiting-v0"):
        print(f"env steps/s      {env_id:20s} {env_steps_per_second(env_id):7.0f}")
    print(f"env steps/s with 320x240 rendering (gaiting) "
          f"{env_steps_per_second('OpenHandGaiting-v0', 300, render=True):7.0f}")
    for width, height in ((320, 240), (640, 480)):
        print(f"frames/s {width}x{height} (0.02 s physics between frames) "
              f"{frames_per_second(width, height):7.1f}")
    if args.node:
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        print(f"sim node real-time factor, fast mode       {node_real_time_factor(False):7.1f}")
        print(f"sim node real-time factor, 320x240 @ 30 Hz {node_real_time_factor(True):7.1f}")


if __name__ == "__main__":
    main()
