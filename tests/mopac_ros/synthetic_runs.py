"""Synthetic recorded runs: `/mopac/transition` messages of a small linear system, written with
the project's MCAP writer exactly as the recorder would store them (used by tests and bench)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from rclpy.serialization import serialize_message

from mopac_ros import segments
from mopac_ros.recorder.mcap_log import QosProfile, RunWriter, Topic

OBS_DIM, ACT_DIM = 3, 2
T0 = 1_700_000_000_000_000_000
DT_NS = 50_000_000  # 20 Hz, the env node's default control rate


def transition_msg(obs: np.ndarray, action: np.ndarray, reward: float, next_obs: np.ndarray,
                   step: int, episode: int, terminated: bool = False, truncated: bool = False,
                   evaluation: bool = False, valid: bool = True):
    values = {"obs": obs, "action": action, "reward": reward, "next_obs": next_obs,
              "terminated": float(terminated), "truncated": float(truncated), "step": step,
              "episode": episode, "evaluation": float(evaluation), "valid": float(valid)}
    return segments.to_msg(segments.pack({k: values[k] for k in segments.TRANSITION}))


def write_synthetic_run(run: Path, steps: int, seed: int = 0, episode_length: int = 50,
                        nan_at: tuple[int, ...] = (), invalid_at: tuple[int, ...] = ()) -> int:
    """`steps` transitions of x' = 0.9 x + B a, reward = -|x'|, 50-step episodes. A transition
    numbered in `nan_at` carries a NaN reward (malformed); one in `invalid_at` has valid = 0.
    Returns the number of messages written."""
    rng = np.random.default_rng(seed)
    b = rng.normal(0, 0.3, (OBS_DIM, ACT_DIM))
    with RunWriter(run) as writer:
        writer.add_topic(Topic("/mopac/transition", "std_msgs/msg/Float64MultiArray",
                               [QosProfile(depth=100)]))
        obs = rng.normal(0, 1, OBS_DIM)
        for i in range(steps):
            action = rng.uniform(-1, 1, ACT_DIM)
            nxt = 0.9 * obs + b @ action
            step = i % episode_length
            reward = float("nan") if i in nan_at else -float(np.abs(nxt).sum())
            msg = transition_msg(obs, action, reward, nxt, step, i // episode_length,
                                 truncated=step == episode_length - 1, valid=i not in invalid_at)
            writer.write("/mopac/transition", serialize_message(msg), T0 + i * DT_NS)
            obs = rng.normal(0, 1, OBS_DIM) if step == episode_length - 1 else nxt
    return steps
