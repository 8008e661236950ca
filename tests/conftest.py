"""Shared pytest set-up: ROS 2 confined to this host, and a fresh ROS domain per test."""

from __future__ import annotations

import hashlib
import itertools
import os

import pytest

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("OMP_NUM_THREADS", "1")

# Concurrent pytest runs on one machine start at different offsets (ROS_DOMAIN_ID, else one drawn
# per run), and the workers of one run (pytest-xdist's `-n`: gw0, gw1, ...) 97 ids apart from the
# same offset, so their ids never meet; each test takes the next id. (Drawn per worker, as before,
# two workers' ids could meet: a test then saw another test's graph.)
_WORKER = int(os.environ.get("PYTEST_XDIST_WORKER", "gw0").removeprefix("gw") or 0)
_RUN = os.environ.get("PYTEST_XDIST_TESTRUNUID") or str(os.getpid())
_BASE = (int(os.environ.get("ROS_DOMAIN_ID", "0"))
         or 1 + int(hashlib.sha256(_RUN.encode()).hexdigest(), 16) % 200) + 97 * _WORKER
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
    `make test`'s two workers (`-n 2 --dist loadfile --no-loadscope-reorder`) the other worker
    runs the rest beside it. Without `--no-loadscope-reorder` xdist (3.6+) hands out files by
    their number of tests, most first, and the sim graph's three tests start near the end."""
    def rank(item: pytest.Item) -> int:
        path = item.nodeid  # always with "/"
        return 0 if "integration/test_sim_graph.py" in path else 1 if "integration/" in path else 2
    items.sort(key=rank)

