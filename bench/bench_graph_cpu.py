"""CPU of the robot graph's processes while the hand stands still, for each single-threaded
executor (`MOPAC_ROS_EXECUTOR` = events, rclpy's EventsExecutor, and single, its
SingleThreadedExecutor), side by side in one run.

Each round starts `python -m bringup twin --except learner`: every node of the robot's graph on
the hardware twin (emulated Dynamixel buses on the MuJoCo scene, rendered camera, AprilTag
tracker, recorder), no learner, so the env node waits for one and the hand holds its pose while
the sensors stream, as between episodes while the learner trains. Once the env node says it
waits, and `--settle` s later, it reads each node process's CPU time (it and its child
processes, /proc) over `--seconds` s, then stops the graph (SIGINT, the ordered shutdown).
Rounds alternate the executors, `--rounds` of each. Figures are % of one core.

Run: .venv/bin/python bench/bench_graph_cpu.py [--seconds 60] [--rounds 2] [--settle 10]
         [--domain 79] [--out runs/graph-cpu]
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from proc_stats import cpu_seconds  # bench/, this script's folder

EXECUTORS = ("events", "single")


def _children() -> dict[int, list[int]]:
    tree: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                ppid = int(Path(f"/proc/{entry}/stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError):
                continue
            tree.setdefault(ppid, []).append(int(entry))
    return tree


def _module(pid: int) -> str:
    args = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
    return args[args.index(b"-m") + 1].decode() if b"-m" in args else args[0].decode()


def node_cpu(bringup: int) -> dict[str, float]:
    """CPU seconds so far of each node process of a bringup (with its own child processes,
    e.g. the twin's camera), by module name."""
    tree = _children()
    cpu = {}
    for pid in tree.get(bringup, []):
        family, todo = [], [pid]
        while todo:
            family.append(todo.pop())
            todo += tree.get(family[-1], [])
        cpu[_module(pid)] = sum(cpu_seconds(p) for p in family)
    return cpu


def one_round(executor: str, run: Path, domain: int, settle: float, seconds: float) -> dict:
    env = dict(os.environ, MOPAC_ROS_EXECUTOR=executor, MUJOCO_GL="egl",
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", OMP_NUM_THREADS="1")
    log = (run.parent / f"{run.name}.log").open("w")
    graph = subprocess.Popen([sys.executable, "-m", "bringup", "twin", "--except", "learner",
                              "--domain", str(domain), "--run-dir", str(run)],
                             env=env, stdout=log, stderr=subprocess.STDOUT)
    try:
        env_log, deadline = run / "logs" / "env.log", time.monotonic() + 300
        while not (env_log.exists() and "waiting for a learner" in env_log.read_text()):
            if graph.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"the graph did not come up: {log.name}")
            time.sleep(1.0)
        time.sleep(settle)
        before, load = node_cpu(graph.pid), os.getloadavg()[0]
        time.sleep(seconds)
        after = node_cpu(graph.pid)
        if graph.poll() is not None:
            raise RuntimeError(f"the graph stopped while measured: {log.name}")
        return {"cpu": {m: 100 * (after[m] - before.get(m, 0.0)) / seconds for m in after},
                "load": (load, os.getloadavg()[0])}
    finally:
        graph.send_signal(signal.SIGINT)
        try:
            graph.wait(120)
        except subprocess.TimeoutExpired:
            graph.kill()
        log.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=60.0, help="measured window per round")
    parser.add_argument("--settle", type=float, default=10.0, help="s after the env node waits")
    parser.add_argument("--rounds", type=int, default=2, help="rounds of each executor")
    parser.add_argument("--domain", type=int, default=79)
    parser.add_argument("--out", type=Path, default=Path("runs/graph-cpu"))
    args = parser.parse_args()
    out = args.out / time.strftime("%Y%m%d-%H%M%S")  # a run folder per round, in it
    out.mkdir(parents=True)
    results: dict[str, list[dict]] = {e: [] for e in EXECUTORS}
    for i in range(args.rounds):
        for executor in EXECUTORS:
            result = one_round(executor, out / f"{executor}-{i}", args.domain, args.settle,
                               args.seconds)
            results[executor].append(result)
            print(f"round {i} {executor}: total {sum(result['cpu'].values()):.0f} % of a core, "
                  f"load average {result['load'][0]:.1f} -> {result['load'][1]:.1f}", flush=True)
    modules = sorted({m for rs in results.values() for r in rs for m in r["cpu"]})
    print(f"\n% of one core per process, mean of {args.rounds} rounds of {args.seconds:.0f} s "
          f"(each round's figure in brackets)")
    print(f"| process | {' | '.join(EXECUTORS)} |\n|---|{'---|' * len(EXECUTORS)}")
    for module in [*modules, "total"]:
        cells = []
        for executor in EXECUTORS:
            values = [sum(r["cpu"].values()) if module == "total" else r["cpu"].get(module, 0.0)
                      for r in results[executor]]
            cells.append(f"{sum(values) / len(values):.1f} "
                         f"({', '.join(f'{v:.1f}' for v in values)})")
        print(f"| {module} | {' | '.join(cells)} |")


if __name__ == "__main__":
    main()
