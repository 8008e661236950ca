"""Multi-turn unwrapping of 0..4095 readings."""

from __future__ import annotations

import math

import pytest

from openhand_driver.unwrap import Unwrapper


def _turn(speeds: list[float], dt: float, use_velocity: bool = True) -> tuple[float, float]:
    """Drive a true angle (counts) through `speeds` (counts/s, one per read); returns
    (true final position, unwrapped final position)."""
    true = 1000.0
    u = Unwrapper()
    u.update(int(true))
    for v in speeds:
        true += v * dt
        u.update(math.floor(true) % 4096, v if use_velocity else 0.0, dt)
    return true, u.total


def test_slow_turns_both_ways_without_velocity():
    speeds = [900.0] * 100 + [-900.0] * 250  # ~2.2 turns up, then ~3.3 turns down
    true, total = _turn(speeds, 0.1, use_velocity=False)
    assert total == pytest.approx(true, abs=1.0)


@pytest.mark.parametrize("speed", [30_000.0, -30_000.0])
def test_fast_turns_use_the_reported_velocity(speed):
    # 30000 counts/s: 1500 counts per read at 20 Hz, 3600 (~0.9 turn) at ~8 Hz.
    for dt in (0.05, 0.12):
        true, total = _turn([speed] * 40, dt)
        assert total == pytest.approx(true, abs=1.0)


def test_more_than_half_a_turn_between_reads_needs_velocity():
    # Without velocity a 3000-count step looks like -1096; with it, it is right.
    u = Unwrapper()
    u.update(0)
    assert u.update(3000) == -1096
    u.reset(0)
    assert u.update(3000, velocity=3000.0, dt=1.0) == 3000


def test_reset_sets_the_turn_count():
    u = Unwrapper()
    u.reset(4000, total=-96.0)
    assert u.update(10) == pytest.approx(10.0)
