"""The calibration helper against the emulated bus, with one joint turned by hand."""

from __future__ import annotations

import re

import pytest

from openhand_driver.calibrate import main, suggest
from openhand_driver.motors import RAD_PER_COUNT, Motor


def test_suggest_puts_zero_at_the_start_end_and_limits_inside_the_range():
    line = suggest("pair", 12, first=3000, low=1000, high=3000, margin=0.05)
    assert "direction: -1" in line and "zero_offset: 3000" in line
    lower, upper = map(float, re.findall(r"(?:lower|upper): ([\d.]+)", line))
    motor = Motor("pair", 12, -1, 3000, lower, upper)
    assert motor.to_rad(3000) == 0.0 and motor.to_rad(1000) == pytest.approx(2000 * RAD_PER_COUNT)
    assert lower == 0.05 and upper == pytest.approx(2000 * RAD_PER_COUNT - 0.05, abs=1e-4)


def test_suggest_centres_the_twist():
    line = suggest("twist", 13, first=1300, low=1300, high=2700, margin=0.05)
    assert "direction: 1" in line and "zero_offset: 2000" in line
    lower, upper = map(float, re.findall(r"(?:lower|upper): (-?[\d.]+)", line))
    assert lower == -upper == pytest.approx(-(700 * RAD_PER_COUNT - 0.05), abs=1e-4)


def test_calibrate_reads_the_range_a_joint_was_moved_through(emulator, capsys):
    for servo in emulator.servos.values():
        servo.table[64] = 1  # torque on: the helper must switch it off
    with emulator.lock:
        emulator.servo(11).external_velocity = 600.0  # counts/s, someone closing the finger
    main(["--port", emulator.path, "--seconds", "1.0"])
    out = capsys.readouterr().out
    assert not any(s.torque_on for s in emulator.servos.values())
    finger = next(line for line in out.splitlines() if line.strip().startswith("finger:"))
    assert "id: 11" in finger and "direction: 1" in finger
    zero = int(re.search(r"zero_offset: (\d+)", finger).group(1))
    assert abs(zero - 2048) <= 30  # the first reading, where the joint started
    upper = float(re.search(r"upper: ([\d.]+)", finger).group(1))
    assert upper > 0.2  # it saw the joint turn by several hundred counts
