"""Offline training from recorded runs, replay of a run onto the graph, and reindexing.

    python -m mopac_ros.offline train RUN_DIR... --out DIR [--algo mopac] [--epochs N]
                                      [--set key=value ...] [--resume [--keep-checkpoint-settings]]
    python -m mopac_ros.offline replay RUN_DIR [--rate 1.0] [--topics T ...]
    python -m mopac_ros.offline reindex RUN_DIR

`train` reads every `/mopac/transition` of the runs in recorded order (no ROS needed) and feeds
them to a `mopac_ros.learner.learning.Learner`, training every `model_train_freq`
transitions: each model fit and MPR round when it falls due and the SAC steps the transitions
earn, as the learner node does online; `--epochs N` adds N epochs of updates on the fixed data.
It prints a line per `epoch_length` transitions and per extra epoch: the transitions learned
from, gradient steps, model and Q losses (no evaluation returns: the recorded runs' are not the
offline agent's). It leaves a checkpoint in `--out` that the learner node resumes from
(`-p run_dir:=DIR`) or warm-starts from (`-p init_from:=DIR`). `--resume` continues that
checkpoint with more runs; `--algo`, `--task`, `--seed` and `--set` given with it must match the
checkpoint's, or it refuses and names the differences (`--keep-checkpoint-settings`: continue
with the checkpoint's).

`replay` republishes a run's messages with their recorded types, QoS and timing (receive-time
gaps divided by `--rate`), as `ros2 bag play` does. `reindex` repairs a run whose recorder was
killed (`mopac_ros.recorder.reindex`).
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from collections.abc import Collection, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from mopac_core.logger import progress_line
from mopac_ros import segments
from mopac_ros.recorder.mcap_reader import RunReader
from mopac_ros.recorder.mcap_writer import McapLogError
from mopac_ros.recorder.qos import adapted_qos
from mopac_ros.recorder.reindex import reindex
from ros_support.topics import TRANSITION

if TYPE_CHECKING:  # torch is imported only for training, not for replay or reindex
    from mopac_ros.learner.learning import Learner, LearnerConfig

log = logging.getLogger(__name__)


@dataclass
class LoadStats:
    """What reading transitions out of runs found."""

    runs: int = 0
    messages: int = 0
    malformed: list[str] = field(default_factory=list)
    """why messages were dropped (bad segment table, NaN), one entry each"""


def read_transitions(runs: Iterable[str | Path], stats: LoadStats | None = None,
                     topic: str = TRANSITION) -> Iterator[dict[str, np.ndarray]]:
    """The segments of every transition message of `runs`, in order; a malformed message is
    logged, noted in `stats.malformed` and skipped."""
    stats = stats if stats is not None else LoadStats()
    for run in runs:
        stats.runs += 1
        for raw, msg in RunReader(run).decoded([topic]):
            stats.messages += 1
            try:
                yield segments.from_msg(msg)
            except segments.SegmentError as exc:
                reason = f"{run} at {raw.log_time_ns} ns: {exc}"
                log.warning("dropping transition: %s", reason)
                stats.malformed.append(reason)


@dataclass
class OfflineResult:
    """Outcome of `train_offline`."""

    learner: Learner
    checkpoint: Path
    stats: LoadStats
    observed: int
    """transitions the learner accepted"""
    rejected: int
    """transitions the learner refused (wrong sizes, action outside [-1, 1])"""
    metrics: dict[str, float]


def train_offline(runs: Sequence[str | Path], cfg: LearnerConfig, epochs: int = 0,
                  resume: bool = False, quiet: bool = True,
                  asked: Collection[str] = ()) -> OfflineResult:
    """Feed the runs' transitions to a learner in `cfg.run_dir`, train, save.

    Sizes come from the first transition when `cfg.obs_dim`/`cfg.act_dim` are 0. With
    `resume`, the learner saved in `cfg.run_dir` continues (its buffers grow by these runs);
    `asked` names the fields of `cfg` the caller set (task, algo, seed, overrides): one that
    differs from the checkpoint's raises CheckpointError naming it, unless
    `cfg.keep_checkpoint_settings`. Unless `quiet`, prints a progress line per `epoch_length`
    transitions and per extra epoch.
    """
    from mopac_ros.learner.learning import Learner

    stats = LoadStats()
    transitions = read_transitions(runs, stats)
    first = next(transitions, None)
    if first is None:
        raise McapLogError(f"no usable {TRANSITION} messages in {list(map(str, runs))}")
    if resume:
        learner = Learner.resume(cfg.run_dir, quiet=True, requested=cfg, asked=asked)
    else:
        if Learner.has_checkpoint(cfg.run_dir):
            raise McapLogError(f"{cfg.run_dir} already has a checkpoint; pass --resume to "
                               "continue it or choose another --out")
        cfg.obs_dim = cfg.obs_dim or first["obs"].size
        cfg.act_dim = cfg.act_dim or first["action"].size
        learner = Learner(cfg, quiet=True)  # its progress lines would show the runs' returns
    agent = learner.agent
    rejected_before = learner.rejected
    observed = 0
    metrics: dict[str, float] = {}
    started, lines = time.monotonic(), 0

    def progress() -> None:
        nonlocal lines
        lines += 1
        if not quiet:
            progress_line({**metrics, "epoch": lines, "env_steps": agent.env_steps,
                           "updates": agent.updates, "time/wall": time.monotonic() - started},
                          0)

    for parts in _chain(first, transitions):
        if learner.observe(parts):
            observed += 1
            if observed % agent.cfg.model_train_freq == 0:  # each model fit when it is due
                metrics.update(learner.train())
            if observed % agent.cfg.epoch_length == 0:
                progress()
    metrics.update(learner.train())
    if observed % agent.cfg.epoch_length:
        progress()
    if agent.warming_up and not epochs:
        log.warning("only %d transitions: fewer than random_steps=%d, nothing trained",
                    agent.env_steps, agent.cfg.random_steps)
    for _ in range(epochs):
        metrics.update(learner.train_epochs(1))
        progress()
    learner.metrics.update(metrics)
    learner.finish()
    return OfflineResult(learner, Path(cfg.run_dir), stats, observed,
                         learner.rejected - rejected_before, metrics)


def _chain(first: dict[str, np.ndarray],
           rest: Iterator[dict[str, np.ndarray]]) -> Iterator[dict[str, np.ndarray]]:
    yield first
    yield from rest


# ----------------------------------------------------------------------------- replay


def replay(run_dir: str | Path, rate: float = 1.0, topics: Sequence[str] | None = None,
           wait_for_subscribers: float = 0.0, ros_args: Sequence[str] | None = None) -> int:
    """Publish the run's messages (raw CDR) with their original timing; return the count.

    `wait_for_subscribers` > 0: first wait up to that many seconds for every publisher to
    have a subscriber (so nothing is published into the void).
    """
    import rclpy

    from mopac_ros.recorder.recorder_node import message_class, rclpy_qos
    from ros_support.node import wait_for_acks

    if rate <= 0:
        raise ValueError(f"rate must be > 0, not {rate}")
    reader = RunReader(run_dir)
    recorded = reader.topics()
    chosen = list(recorded) if not topics else list(topics)
    unknown = [t for t in chosen if t not in recorded]
    if unknown:
        raise McapLogError(f"{run_dir} has no topic(s) {unknown}; it has {sorted(recorded)}")
    rclpy.init(args=ros_args)
    node = rclpy.create_node("replay")
    count = 0
    try:
        pubs = {name: node.create_publisher(message_class(recorded[name].type), name,
                                            rclpy_qos(adapted_qos(recorded[name].qos, 10)))
                for name in chosen}
        deadline = time.monotonic() + wait_for_subscribers
        while wait_for_subscribers and time.monotonic() < deadline and not all(
                p.get_subscription_count() for p in pubs.values()):
            rclpy.spin_once(node, timeout_sec=0.05)
        start: tuple[float, int] | None = None
        for msg in reader.messages(chosen):
            if start is None:
                start = (time.monotonic(), msg.log_time_ns)
            delay = start[0] + (msg.log_time_ns - start[1]) * 1e-9 / rate - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            pubs[msg.topic].publish(msg.data)
            count += 1
            last = (time.monotonic(), msg.log_time_ns)
        wait_for_acks(node, list(pubs.values()), 5.0)  # reliable subscribers get the last ones
        spans = "" if start is None else (
            f" in {last[0] - start[0]:.3f} s (recorded over "
            f"{(last[1] - start[1]) * 1e-9:.3f} s, rate {rate:g})")
        node.get_logger().info(f"replayed {count} messages of {len(chosen)} topics{spans}")
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return count


# ----------------------------------------------------------------------------- command line


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m mopac_ros.offline", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    train = sub.add_parser("train", help="train an agent on the transitions of recorded runs")
    train.add_argument("runs", nargs="+", help="run folders (rosbag2 MCAP)")
    # defaults (None here) are LearnerConfig's, so a resume can tell what was asked for
    train.add_argument("--algo", help="mopac, mbpo, sac or mbrl (default mopac)")
    train.add_argument("--out", required=True, help="learner run folder for the checkpoint")
    train.add_argument("--epochs", type=int, default=0,
                       help="extra epochs of updates on the fixed data after the replay")
    train.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                       help="agent setting, e.g. --set mpr.num_samples=50 (repeatable)")
    train.add_argument("--task", help="Gymnasium id of the task: agent preset and termination "
                                      "(default: the learner's, the simulated valve)")
    train.add_argument("--seed", type=int, help="(default 0)")
    train.add_argument("--device", default="cpu",
                       help="torch device of training: cpu (default), cuda, cuda:N")
    train.add_argument("--resume", action="store_true",
                       help="continue the checkpoint already in --out (any of --algo, --task, "
                            "--seed, --set given must match it)")
    train.add_argument("--keep-checkpoint-settings", action="store_true",
                       help="with --resume: continue with the checkpoint's settings where the "
                            "options given differ (instead of refusing)")
    play = sub.add_parser("replay", help="republish a run with its original timing")
    play.add_argument("run")
    play.add_argument("--rate", type=float, default=1.0, help="playback speed factor")
    play.add_argument("--topics", nargs="+", help="only these topics")
    play.add_argument("--wait-for-subscribers", type=float, default=0.0, metavar="SECONDS",
                      help="wait up to SECONDS for each topic to have a subscriber")
    fix = sub.add_parser("reindex", help="repair a run whose recorder was killed")
    fix.add_argument("run")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    ros_args: list[str] = []
    if "--ros-args" in argv:
        ros_args = argv[argv.index("--ros-args"):]
        argv = argv[:argv.index("--ros-args")]
    parser = _parser()
    args = parser.parse_args(argv)
    if args.command == "train" and args.keep_checkpoint_settings and not args.resume:
        parser.error("--keep-checkpoint-settings applies to --resume only")
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    try:
        if args.command == "train":
            from mopac_ros.learner.learning import LearnerConfig

            given = {k: getattr(args, k) for k in ("algo", "task", "seed")
                     if getattr(args, k) is not None}
            cfg = LearnerConfig(run_dir=args.out, overrides=args.set, device=args.device,
                                keep_checkpoint_settings=args.keep_checkpoint_settings, **given)
            asked = [*given, *(["overrides"] if args.set else [])]
            result = train_offline(args.runs, cfg, args.epochs, args.resume, quiet=False,
                                   asked=asked)
            print(f"{result.observed} transitions from {result.stats.runs} run(s) "
                  f"({len(result.stats.malformed)} malformed, {result.rejected} rejected); "
                  f"{result.learner.agent.updates} gradient steps; checkpoint in "
                  f"{result.checkpoint}\nresume on the graph with: python -m mopac_ros.learner "
                  f"--ros-args -p init_from:={result.checkpoint}")
        elif args.command == "replay":
            replay(args.run, args.rate, args.topics, args.wait_for_subscribers,
                   ["python", *ros_args])
        else:
            rewritten = reindex(args.run)
            print(f"reindexed {len(rewritten)} file(s) of {args.run}")
    except (McapLogError, ValueError, KeyError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
