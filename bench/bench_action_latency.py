"""Action latency of the sim graph while the learner trains in the background, with the learner
on the same host and on another one.

Starts the sim node (real time, no rendering), the env node at 20 Hz (dt 0.05 s, action deadline
`--deadline`) and a MoPAC learner that trains as data arrives (`wait_for_training` off, so model
fits, MPR and SAC updates overlap acting). The env node measures observation-published ->
action-received (wall clock) and reports p50/p99/max and missed deadlines on /diagnostics.

`--hosts one`: every process on this host, LOCALHOST discovery (UDP on 127.0.0.1 and shared
memory). `--hosts two`: the learner in its own network namespace, joined to the sim's and env's
by a veth pair (tests/netns.py; needs root), SUBNET discovery, UDP only: each observation and
action crosses the veth, as between the robot PC and a workstation. Default: both, one after the
other in the same run.

Run: .venv/bin/python bench/bench_action_latency.py [--steps 1000] [--deadline 0.04]
         [--domain 77] [--hosts one two] [--no-training]
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # tests.netns, run from anywhere

import rclpy
from diagnostic_msgs.msg import DiagnosticArray

from tests.netns import NO_SHARED_MEMORY, TwoHosts


def start(module: str, params: dict[str, object], env: dict[str, str], log,
          prefix: list[str] = ()) -> subprocess.Popen:
    args = [*prefix, sys.executable, "-m", module, "--ros-args"]
    for key, value in params.items():
        text = str(value).lower() if isinstance(value, bool) else str(value)
        args += ["-p", f"{key}:={text}"]
    return subprocess.Popen(args, env=env, stdout=log, stderr=subprocess.STDOUT,
                            start_new_session=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=1000, help="steps measured after warm-up")
    parser.add_argument("--deadline", type=float, default=0.04, help="action timeout (s)")
    parser.add_argument("--domain", type=int, default=77)
    parser.add_argument("--hosts", nargs="+", choices=("one", "two"), default=["one", "two"])
    parser.add_argument("--no-training", action="store_true",
                        help="baseline: the learner only acts (random warm-up never ends)")
    parser.add_argument("--learner-netns", help=argparse.SUPPRESS)  # set by --hosts two
    args = parser.parse_args()
    if args.learner_netns:  # this process runs on the robot's host (namespace)
        measure(args, ["ip", "netns", "exec", args.learner_netns])
        return
    for hosts in args.hosts:
        if hosts == "one":
            measure(args)
            continue
        with TwoHosts() as two:
            cmd = [*two.prefix("robot"), sys.executable, __file__, "--steps", str(args.steps),
                   "--deadline", str(args.deadline), "--domain", str(args.domain),
                   "--learner-netns", two.ns["learner"],
                   *(["--no-training"] if args.no_training else [])]
            subprocess.run(cmd, check=True)


def measure(args: argparse.Namespace, learner_prefix: list[str] = ()) -> None:
    """Run the graph until `args.steps` steps after the warm-up; print the latency figures."""
    two = bool(learner_prefix)
    os.environ.update(ROS_DOMAIN_ID=str(args.domain),
                      ROS_AUTOMATIC_DISCOVERY_RANGE="SUBNET" if two else "LOCALHOST",
                      **(NO_SHARED_MEMORY if two else {}))
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONUNBUFFERED="1")
    run_dir = tempfile.mkdtemp(prefix="latency_")
    warmup = 250
    with open(f"{run_dir}/graph.log", "w") as log:
        procs = [
            start("mopac_ros.sim", {"render": False, "real_time_factor": 1.0}, env, log),
            start("mopac_ros.learner", {
                "algo": "mopac", "run_dir": f"{run_dir}/learner", "use_sim_time": True,
                "plot": False, **({"overrides": "[random_steps=1000000000]"}
                                  if args.no_training else {})}, env, log, learner_prefix),
            start("mopac_ros.env", {"use_sim_time": True, "dt": 0.05,
                                    "action_timeout": args.deadline, "eval_episodes": 0,
                                    "wait_for_training": False, "home_time": 0.1}, env, log),
        ]
        rclpy.init()
        node = rclpy.create_node("latency_probe")
        latest: dict[str, str] = {}

        def on_diag(msg: DiagnosticArray) -> None:
            for status in msg.status:
                if status.name == "mopac_env":
                    latest.clear()
                    latest.update({kv.key: kv.value for kv in status.values})
        node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 10)
        started = time.monotonic()
        base: dict[str, str] = {}
        try:
            while time.monotonic() - started < 3600:
                rclpy.spin_once(node, timeout_sec=0.5)
                step = int(latest.get("step", 0))
                if not base and step >= warmup:
                    base = dict(latest)  # learner now trains in the background
                if base and step >= int(base["step"]) + args.steps:
                    break
        finally:
            for proc in reversed(procs):
                if proc.poll() is None:
                    os.killpg(proc.pid, signal.SIGINT)
            for proc in procs:
                try:
                    proc.wait(30)
                except subprocess.TimeoutExpired:
                    os.killpg(proc.pid, signal.SIGKILL)
            node.destroy_node()
            rclpy.try_shutdown()
    steps = int(latest["step"]) - int(base["step"])
    missed = int(latest["missed_actions"]) - int(base["missed_actions"])
    what = "only acting" if args.no_training else "training in the background"
    where = "on another host (veth, UDP)" if two else "on this host"
    print(f"env at 20 Hz, deadline {args.deadline * 1e3:.0f} ms, MoPAC learner {where}, {what}; "
          f"last {latest['latency_samples']} actions:")
    print(f"  steps measured {steps} | missed deadlines {missed} | "
          f"p50 {latest['action_latency_p50_ms']} ms | p99 {latest['action_latency_p99_ms']} ms "
          f"| max {latest['action_latency_max_ms']} ms  (logs: {run_dir}/graph.log)")


if __name__ == "__main__":
    main()
