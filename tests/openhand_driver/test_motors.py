"""Unit conversions and the one limit check."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import yaml

from mopac_ros.tasks import MOTOR_NAMES, SIM_MOTOR_LIMITS
from openhand_driver.motors import (
    JOINT_NAMES,
    Motor,
    amps_to_current_units,
    check_unique_ids,
    clip_goals,
    default_hand,
)

DEFAULT_LIMITS = {m.name: (m.lower, m.upper) for m in default_hand()}
CONFIG = Path(__file__).parents[2] / "openhand_driver" / "config" / "hand_driver.yaml"


def test_counts_and_radians_round_trip_with_direction_and_offset():
    m = Motor("pair", 12, direction=-1, zero_offset=4096)
    assert m.to_rad(4096) == 0.0
    assert m.to_rad(3072) == pytest.approx(math.pi / 2)  # a quarter turn back is +90 deg
    for angle in (0.3, 1.0, 2.5, 5.6):
        assert m.to_rad(m.to_counts(angle)) == pytest.approx(angle, abs=2 * math.pi / 4096)
    forward = Motor("twist", 13, zero_offset=100)
    assert forward.to_counts(math.pi) == 100 + 2048


def test_velocity_and_current_units():
    m = Motor("finger", 11, direction=-1)
    assert m.velocity_to_rad_s(100) == pytest.approx(-100 * 0.229 * 2 * math.pi / 60)
    # 2.3 A (855 units) is the stall current: ~4.1 N·m.
    assert abs(m.current_to_effort(855)) == pytest.approx(4.1, rel=0.01)
    assert amps_to_current_units(0.92) == 342


def test_default_table_is_the_labs_encoder_ranges_in_the_sims_convention():
    hand = {m.name: m for m in default_hand()}
    # The lab's encoder targets: int(4095 * fraction) for min [.32 .4 .05 .05], max [.67 .9 .5 .5].
    assert {n: m.count_limits() for n, m in hand.items()} == {
        "twist": (1310, 2743), "pair": (1638, 3685), "finger": (204, 2047), "thumb": (204, 2047)}
    assert [hand[n].servo_id for n in JOINT_NAMES] == [13, 12, 11, 10]
    assert [hand[n].direction for n in JOINT_NAMES] == [1, -1, 1, 1]
    for name in ("pair", "finger", "thumb"):  # 0 = open: the lab's command 0
        opened = 3685 if name == "pair" else 204
        assert hand[name].to_rad(opened) == 0.0 and hand[name].lower == 0.0
    assert hand["twist"].lower == pytest.approx(-hand["twist"].upper, abs=2e-3)  # centred
    assert tuple(MOTOR_NAMES) == JOINT_NAMES  # the sim's names, in the same order
    for name, (low, high) in SIM_MOTOR_LIMITS.items():  # sim goals reach the real hand unclipped
        assert hand[name].lower <= low < high <= hand[name].upper, name


def test_shipped_yaml_matches_the_default_table():
    params = yaml.safe_load(CONFIG.read_text())["hand_driver"]["ros__parameters"]
    for m in default_hand():
        row = params[m.name]
        assert (row["id"], row["direction"], row["zero_offset"]) == (
            m.servo_id, m.direction, m.zero_offset)
        yaml_motor = Motor(m.name, row["id"], row["direction"], row["zero_offset"],
                           row["lower"], row["upper"])
        assert yaml_motor.count_limits() == m.count_limits(), m.name


def test_clamp_counts_keeps_self_set_goals_within_the_limits():
    finger = next(m for m in default_hand() if m.name == "finger")
    assert finger.clamp_counts(100) == 204 and finger.clamp_counts(3000) == 2047
    assert finger.clamp_counts(1000) == 1000


def test_count_limits_are_ordered_for_reversed_joints():
    pair = next(m for m in default_hand() if m.name == "pair")
    low, high = pair.count_limits()
    assert low < high
    angles = sorted([pair.to_rad(low), pair.to_rad(high)])
    assert angles == pytest.approx(list(DEFAULT_LIMITS["pair"]), abs=1e-3)


def test_clip_goals_clips_and_names_violations():
    names = list(JOINT_NAMES)
    lows = [DEFAULT_LIMITS[n][0] for n in names]
    goals = [lows[0] - 1.0, DEFAULT_LIMITS["pair"][1] + 5.0, lows[2] + 0.1, lows[3]]
    clipped, violations = clip_goals(names, goals, DEFAULT_LIMITS)
    assert clipped[0] == lows[0] and clipped[1] == DEFAULT_LIMITS["pair"][1]
    assert clipped[2] == pytest.approx(lows[2] + 0.1) and clipped[3] == lows[3]
    assert violations == ["twist", "pair"]


@pytest.mark.parametrize("goal", [math.nan, math.inf, -math.inf])
def test_clip_goals_rejects_non_finite(goal):
    with pytest.raises(ValueError, match="non-finite"):
        clip_goals(["twist", "thumb"], [0.5, goal], DEFAULT_LIMITS)


def test_clip_goals_rejects_unknown_joints_and_length_mismatch():
    with pytest.raises(ValueError, match="unknown"):
        clip_goals(["wrist"], [0.0], DEFAULT_LIMITS)
    with pytest.raises(ValueError, match="names but"):
        clip_goals(["twist", "pair"], [0.5], DEFAULT_LIMITS)


def test_bad_motor_tables_are_refused():
    with pytest.raises(ValueError, match="direction"):
        Motor("twist", 13, direction=2)
    with pytest.raises(ValueError, match="not below"):
        Motor("twist", 13, lower=1.0, upper=0.5)


def test_servo_ids_must_be_unicast_and_unique_on_a_bus():
    with pytest.raises(ValueError, match=r"servo ID must be 0\.\.252, not 254"):
        Motor("twist", 254)
    check_unique_ids([13, 12, 11, 10])
    with pytest.raises(ValueError, match=r"servo ID\(s\) 11, 12 given to more than one joint "
                                         r"\(IDs 12, 11, 12, 11\)"):
        check_unique_ids([12, 11, 12, 11])
