"""Fixtures of bringup's tests: the supervisor as a real process (`python -m bringup`)."""

from __future__ import annotations

import os
import re
from pathlib import Path

import pytest

from tests.ros_helpers import NodeProcess, ros_env, wait_until

ROOT = Path(__file__).resolve().parents[2]
GRAPH = ROOT / "tests" / "bringup" / "graph.yaml"


class Bringup(NodeProcess):
    """`python -m bringup --config FILE --run-dir DIR ARGS...` with its output searchable."""

    def __init__(self, domain_id: int, run_dir: Path, args: list[str], config: Path = GRAPH):
        super().__init__("bringup", domain_id, args=["--config", str(config), "--run-dir",
                                                     str(run_dir), *args],
                         env=ros_env(domain_id, PYTHONPATH=str(ROOT)))
        self.run_dir = run_dir

    def wait_for(self, text: str, timeout: float = 60.0) -> None:
        wait_until(lambda: text in self.output(), timeout, what=f"{text!r} in bringup's output")

    def pid(self, name: str) -> int:
        match = re.search(rf"\[bringup\] started {name} \(.*\) pid (\d+)", self.output())
        assert match, f"no start line of {name}"
        return int(match.group(1))

    def started_pids(self) -> list[int]:
        return [int(m) for m in re.findall(r"\[bringup\] started \S+ \(.*\) pid (\d+)",
                                           self.output())]

    def stops(self) -> list[str]:
        """Lines `NAME SIGNAL` the test nodes wrote when they got a stop signal, in order."""
        path = self.run_dir / "stops.txt"
        return path.read_text().splitlines() if path.exists() else []

    def wait_exit(self, timeout: float = 90.0) -> int:
        wait_until(lambda: not self.alive(), timeout, what="bringup to exit")
        return self.proc.returncode


@pytest.fixture
def bringup(ros_domain_id, tmp_path):
    """Start bringup with `start(args)`; afterwards no process it started may be left."""
    started: list[Bringup] = []

    def start(args: list[str] = (), config: Path = GRAPH) -> Bringup:
        b = Bringup(ros_domain_id, tmp_path / f"run{len(started)}", list(args), config)
        started.append(b)
        return b

    yield start
    for b in started:
        b.stop()
        left = [pid for pid in b.started_pids() if _alive(pid)]
        for pid in left:
            os.kill(pid, 9)
        assert not left, f"bringup left processes running: {left}\n{b.output()}"


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True
