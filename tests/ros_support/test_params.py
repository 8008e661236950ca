"""Config fields with a description and a range: `bounded`, `check_ranges`, and the hand driver's
register-backed ranges; the hand driver refuses bad values with one line, before the bus."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import dataclass

import pytest

from openhand_driver.hand_controller import HandConfig
from openhand_driver.motors import MAX_BUS_WATCHDOG, MAX_CURRENT_LIMIT, WATCHDOG_UNIT
from ros_support.params import bounded, check_ranges, field_docs
from tests.ros_helpers import ros_env


@dataclass
class Example:
    gain: float = bounded(1.0, low=0.0, high=2.0)
    """1; a gain"""
    count: int = bounded(3, low=1)
    """number of things"""
    label: str = "x"
    """no range"""


def test_values_within_and_outside_a_range():
    check_ranges(Example())
    check_ranges(Example(gain=2.0, count=1))  # the bounds are inclusive
    with pytest.raises(ValueError, match=r"parameter arm\.gain must be within 0 to 2, not 2\.5 "
                                         r"\(1; a gain\)"):
        check_ranges(Example(gain=2.5), "arm.")
    with pytest.raises(ValueError, match="count must be within 1 to inf, not 0"):
        check_ranges(Example(count=0))
    assert field_docs(Example)["gain"] == "1; a gain"


def test_hand_config_ranges_are_the_registers():
    assert round(MAX_BUS_WATCHDOG / WATCHDOG_UNIT) == 127  # Bus Watchdog is a signed byte
    assert abs(MAX_CURRENT_LIMIT - 3.209) < 1e-3  # 1193 units of 2.69 mA
    check_ranges(HandConfig(bus_watchdog=MAX_BUS_WATCHDOG, current_limit=MAX_CURRENT_LIMIT))
    for bad in ({"bus_watchdog": 3.0}, {"bus_watchdog": -0.1}, {"current_limit": 3.5},
                {"overload_current": -1.0}, {"overload_time": -0.5}):
        with pytest.raises(ValueError, match=f"parameter {next(iter(bad))} must be within"):
            check_ranges(HandConfig(**bad))


@pytest.mark.parametrize("param_arg, message", [
    ("bus_watchdog:=3.0", "hand_driver: parameter bus_watchdog must be within 0 to 2.54, not 3"),
    ("current_limit:=5", "hand_driver: parameter current_limit must be within 0 to 3.20917"),
    ("pair.id:=13", "hand_driver: servo ID(s) 13 given to more than one joint (IDs 13, 13, 11, "
                    "10)"),
    ("twist.id:=300", "hand_driver: twist: servo ID must be 0..252, not 300"),
])
def test_hand_driver_refuses_bad_parameters_in_one_line(param_arg, message, ros_domain_id):
    result = subprocess.run(
        [sys.executable, "-m", "openhand_driver.hand_driver", "--ros-args", "-p",
         "port:=emulated", "-p", param_arg], env=ros_env(ros_domain_id), capture_output=True,
        text=True, timeout=60)
    assert result.returncode == 1, result.stdout + result.stderr
    assert result.stderr.startswith(message) and result.stderr.count("\n") == 1, result.stderr
    assert "emulated Dynamixel bus" not in result.stdout + result.stderr  # nothing was opened
