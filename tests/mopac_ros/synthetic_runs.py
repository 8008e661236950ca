"""Synthetic recorded runs written with the project's MCAP writer exactly as the recorder would
store them (used by tests and bench): `/mopac/transition` messages of a small linear system, and
a run mixing transitions, camera images and a latched topic."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from rclpy.serialization import serialize_message
from sensor_msgs.msg import Image
from std_msgs.msg import String

from mopac_ros import segments
from mopac_ros.recorder.mcap_writer import RunWriter, Topic, WriterConfig
from mopac_ros.recorder.qos import QosProfile

OBS_DIM, ACT_DIM = 3, 2
T0 = 1_700_000_000_000_000_000
DT_NS = 50_000_000  # 20 Hz, the env node's default control rate
BEST_EFFORT = QosProfile(reliability="best_effort", depth=5)


def transition_msg(obs: np.ndarray, action: np.ndarray, reward: float, next_obs: np.ndarray,
                   step: int, episode: int, terminated: bool = False, truncated: bool = False,
                   evaluation: bool = False, valid: bool = True):
    values = {"obs": obs, "action": action, "reward": reward, "next_obs": next_obs,
              "terminated": float(terminated), "truncated": float(truncated), "step": step,
              "episode": episode, "evaluation": float(evaluation), "valid": float(valid)}
    return segments.to_msg(segments.pack({k: values[k] for k in segments.TRANSITION}))


def write_synthetic_run(run: Path, steps: int, seed: int = 0, episode_length: int = 50,
                        nan_at: tuple[int, ...] = (), invalid_at: tuple[int, ...] = (),
                        evaluation_episodes: tuple[int, ...] = ()) -> int:
    """`steps` transitions of x' = 0.9 x + B a, reward = -|x'|, 50-step episodes. A transition
    numbered in `nan_at` carries a NaN reward (malformed); one in `invalid_at` has valid = 0;
    the episodes numbered in `evaluation_episodes` are evaluations. Returns the number of
    messages written."""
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
            episode = i // episode_length
            msg = transition_msg(obs, action, reward, nxt, step, episode,
                                 truncated=step == episode_length - 1,
                                 evaluation=episode in evaluation_episodes,
                                 valid=i not in invalid_at)
            writer.write("/mopac/transition", serialize_message(msg), T0 + i * DT_NS)
            obs = rng.normal(0, 1, OBS_DIM) if step == episode_length - 1 else nxt
    return steps


def transition_bytes(i: int) -> bytes:
    """A serialized transition numbered `i` (obs, next_obs and step from `i`)."""
    values = {"obs": np.full(3, float(i)), "action": np.array([0.5, -0.5]), "reward": i * 0.1,
              "next_obs": np.full(3, i + 1.0), "step": float(i), "valid": 1.0}
    return serialize_message(segments.to_msg(segments.pack(
        {k: values.get(k, 0.0) for k in segments.TRANSITION})))


def write_mixed_run(run: Path, n: int = 100, config: WriterConfig | None = None) -> RunWriter:
    """An open writer of `run` holding `n` transitions 50 ms apart (`transition_bytes`), a
    best-effort 64x48 rgb8 image every 5th and a latched `/crane/state` every 50th."""
    writer = RunWriter(run, config)
    writer.add_topic(Topic("/mopac/transition", "std_msgs/msg/Float64MultiArray",
                           [QosProfile()]))
    writer.add_topic(Topic("/camera/image_raw", "sensor_msgs/msg/Image", [BEST_EFFORT]))
    writer.add_topic(Topic("/crane/state", "std_msgs/msg/String",
                           [QosProfile(durability="transient_local", depth=1)]))
    rng = np.random.default_rng(0)
    for i in range(n):
        t = T0 + i * 50_000_000
        writer.write("/mopac/transition", transition_bytes(i), t)
        if i % 5 == 0:
            pixels = rng.integers(0, 255, 64 * 48 * 3, dtype=np.uint8).tobytes()
            writer.write("/camera/image_raw", serialize_message(
                Image(height=48, width=64, encoding="rgb8", step=192, data=pixels)), t + 1)
        if i % 50 == 0:
            writer.write("/crane/state", serialize_message(String(data=f"idle {i}")), t + 2)
    return writer
