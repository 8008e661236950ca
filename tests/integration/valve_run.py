"""What the valve graph tests read from a run folder: the learned return against random actions,
and the MCAP log's messages per topic and steps per episode."""

from __future__ import annotations

import csv
from collections import Counter
from pathlib import Path

import numpy as np

from mopac_core.envs import make_env
from mopac_ros import segments


def random_returns(episodes: int = 30, seed: int = 0) -> np.ndarray:
    """Valve rotation (rad per 50-step episode) of uniformly random actions, same task code."""
    env = make_env("OpenHandValve-v0")
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    returns = []
    for _ in range(episodes):
        env.reset()
        total, done = 0.0, False
        while not done:
            _, rew, term, trunc, _ = env.step(rng.uniform(-1, 1, 4).astype(np.float32))
            total, done = total + rew, term or trunc
        returns.append(total)
    return np.array(returns)


def progress(run: Path) -> list[dict[str, str]]:
    """The rows of a learner run folder's progress.csv."""
    with (run / "progress.csv").open() as f:
        return list(csv.DictReader(f))


def learning(rows: list[dict[str, str]]) -> tuple[bool, str]:
    """(whether the run learned, a line saying what it did): whether the policy of one of the last
    three epochs (progress.csv rows), over its deterministic evaluation episodes, turned the valve
    further than 97.7 % of single random episodes do (when in the last epochs learning takes off
    varies from run to run with the graph's timing)."""
    learned = max(float(r["eval/return"]) for r in rows[-3:])
    baseline = random_returns()
    margin = baseline.mean() + 2.0 * baseline.std()
    line = (f"random {baseline.mean():.2f} +- {baseline.std():.2f} rad; learned {learned:.2f} rad; "
            "per epoch " + ", ".join(f"{float(r['eval/return']):.2f}" for r in rows))
    return learned > margin, line


def assert_learned(rows: list[dict[str, str]]) -> None:
    """The run learned (`learning`)."""
    learned, line = learning(rows)
    print(line)
    assert learned, line


def mcap_folder(run: Path) -> Path:
    """The run's one rosbag2 folder."""
    folders = sorted(run.glob("mcap_*"))
    assert len(folders) == 1, folders
    return folders[0]


DECODED = ("/mopac/transition", "/mopac/episode")


def _messages(folder: Path):
    """(topic, message) of every message in the run's MCAP folder, read with rosbags; the
    message deserialised for the topics in DECODED, else None."""
    from rosbags.highlevel import AnyReader

    with AnyReader([folder]) as reader:
        for conn, _, raw in reader.messages():
            yield conn.topic, (reader.deserialize(raw, conn.msgtype)
                               if conn.topic in DECODED else None)


def training_steps_per_epoch(folder: Path) -> list[int]:
    """For each evaluation block in the log, how many valid training transitions came before it
    (what a learner that received them all counts as its env_steps at that epoch's row)."""
    steps, per_epoch, evaluating = 0, [], False
    for topic, msg in _messages(folder):
        if topic != "/mopac/transition":
            continue
        value = segments.from_msg(msg, segments.TRANSITION)
        evaluation = bool(value["evaluation"][0])
        if evaluation and not evaluating:
            per_epoch.append(steps)
        evaluating = evaluation
        steps += int(value["valid"][0] and not evaluation)
    return per_epoch


def logged_episodes(folder: Path) -> tuple[Counter, Counter, dict[int, int]]:
    """(messages per topic, transitions per episode id, each episode's length as its
    /mopac/episode event says)."""
    counts: Counter = Counter()
    per_episode: Counter = Counter()
    lengths: dict[int, int] = {}
    for topic, msg in _messages(folder):
        counts[topic] += 1
        if topic == "/mopac/transition":
            per_episode[int(segments.from_msg(msg, segments.TRANSITION)["episode"][0])] += 1
        elif topic == "/mopac/episode":
            values = {kv.key: kv.value for kv in msg.values}
            lengths[int(values["episode"])] = int(values["length"])
    return counts, per_episode, lengths
