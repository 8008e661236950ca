"""Shared pytest set-up: ROS 2 confined to this host, and a fresh ROS domain per test."""

from __future__ import annotations

import itertools
import os

import pytest

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("OMP_NUM_THREADS", "1")

# Concurrent pytest runs on one machine start at different offsets, and so do the workers of one
# run (pytest-xdist's `-n`: gw0, gw1, ... 97 ids apart); each test takes the next id.
_WORKER = int(os.environ.get("PYTEST_XDIST_WORKER", "gw0").removeprefix("gw") or 0)
_BASE = (int(os.environ.get("ROS_DOMAIN_ID", "0")) or 1 + (os.getpid() * 37) % 200) + 97 * _WORKER
_IDS = itertools.count()


def fresh_domain_id() -> int:
    """A ROS_DOMAIN_ID (1..230) no other test of this run uses (for module-scoped graphs)."""
    return 1 + (_BASE + next(_IDS)) % 230


@pytest.fixture
def ros_domain_id() -> int:
    """A ROS_DOMAIN_ID no other test of this run uses at the same time, also set in os.environ."""
    domain = fresh_domain_id()
    os.environ["ROS_DOMAIN_ID"] = str(domain)
    return domain


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Whole-graph tests first, the sim graph (the longest, ~15 min) at the very front: under
    `make test`'s two workers (`-n 2 --dist loadfile`) the other worker runs the rest beside it."""
    def rank(item: pytest.Item) -> int:
        path = item.nodeid  # always with "/"
        return 0 if "integration/test_sim_graph.py" in path else 1 if "integration/" in path else 2
    items.sort(key=rank)

