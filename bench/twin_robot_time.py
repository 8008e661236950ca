"""Robot time on the hardware twin: the wall-clock time the `twin` profile (the real profile,
MoPAC's robot settings, at real time) takes to reach the valve threshold, and the share of it
the hand stands still waiting for training, for both epoch protocols (`env.wait_for_training`
true and false) and several seeds (issue 17, part 4; docs/benchmarks.md).

Run: .venv/bin/python bench/twin_robot_time.py [--seeds 0 1] [--protocols wait nowait]
     [--threshold 4.0] [--epochs 40] [--max-minutes 60] [--out runs/twin-robot-time]

Each run is `python -m bringup twin` with the seed and the protocol set; it is stopped (SIGINT,
the ordered shutdown) at the first evaluation whose mean return reaches the threshold, when the
learner has done `--epochs`, or after `--max-minutes` of robot time (then "not reached").
Robot time is measured from bringup's start until the learner's CSV row of that evaluation
appears (polled every 5 s). The hand moves during episodes
(`home_time` + `episode_steps` x `dt` each); the rest of the robot time, beyond the graph's
start-up, it stands still (waiting for training at epoch ends, or for the learner to start).
"""

from __future__ import annotations

import argparse
import csv
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

from mopac_ros.env.episodes import EnvConfig

EPISODE_TIME = EnvConfig.home_time + EnvConfig.episode_steps * EnvConfig.dt  # s of hand motion
POLL = 5.0  # s between looks at the learner's CSV
PROTOCOLS = ("wait", "nowait")
"""`env.wait_for_training` true, false; run folders OUT/PROTOCOL-sSEED"""


def reached(progress: Path, threshold: float) -> dict | None:
    """The first row of progress.csv with eval/return >= threshold, or None."""
    if not progress.exists():
        return None
    with progress.open() as f:
        for row in csv.DictReader(f):
            if row.get("eval/return") and float(row["eval/return"]) >= threshold:
                return row
    return None


def episodes_done(run: Path) -> int:
    log = run / "logs" / "env.log"
    return len(re.findall(r"\]: episode \d+ \(", log.read_text())) if log.exists() else 0


def one_run(run: Path, seed: int, wait: bool, threshold: float, epochs: int,
            max_seconds: float) -> dict:
    cmd = [sys.executable, "-m", "bringup", "twin", "--run-dir", str(run),
           "--set", f"learner.seed={seed}", "--set", f"twin.seed={seed}",
           "--set", f"env.wait_for_training={'true' if wait else 'false'}",
           "--set", f"learner.epochs={epochs}"]
    start = time.monotonic()
    run.mkdir(parents=True, exist_ok=True)
    with (run / "bench.out").open("w") as out:
        graph = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT)
        row = None
        while graph.poll() is None and row is None and time.monotonic() - start < max_seconds:
            time.sleep(POLL)
            row = reached(run / "progress.csv", threshold)
        robot = time.monotonic() - start
        episodes = episodes_done(run)
        if graph.poll() is None:
            graph.send_signal(signal.SIGINT)
            graph.wait(300)
    moving = episodes * EPISODE_TIME
    return {"seed": seed, "wait_for_training": wait, "reached": row is not None,
            "epoch": row["epoch"] if row else "", "eval_return": row["eval/return"] if row else "",
            "robot_time_s": round(robot), "episodes": episodes,
            "still_share": round(1.0 - moving / robot, 3)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    parser.add_argument("--protocols", nargs="+", choices=PROTOCOLS, default=list(PROTOCOLS),
                        help="wait: env.wait_for_training true (the paper's); nowait: false")
    parser.add_argument("--threshold", type=float, default=4.0, help="rad per eval episode")
    parser.add_argument("--epochs", type=int, default=40, help="give up after this many")
    parser.add_argument("--max-minutes", type=float, default=60.0,
                        help="robot time after which a run counts as not reached")
    parser.add_argument("--out", default="runs/twin-robot-time")
    args = parser.parse_args()
    for protocol in args.protocols:
        for seed in args.seeds:
            run = Path(args.out) / f"{protocol}-s{seed}"
            print(one_run(run, seed, protocol == "wait", args.threshold, args.epochs,
                          args.max_minutes * 60.0), flush=True)


if __name__ == "__main__":
    main()
