"""Shared pytest set-up: ROS 2 confined to this host, and a fresh ROS domain per test."""

from __future__ import annotations

import itertools
import os

import pytest

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("OMP_NUM_THREADS", "1")

# Concurrent pytest runs on one machine start at different offsets; each test takes the next id.
_BASE = int(os.environ.get("ROS_DOMAIN_ID", "0")) or 1 + (os.getpid() * 37) % 200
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
