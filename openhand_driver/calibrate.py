"""Calibration helper: read the hand's servos with torque off while you move the fingers by hand.

    python -m openhand_driver.calibrate --port /dev/ttyUSB0 [--ids 13 12 11 10] [--seconds 30]

Pings every ID, switches torque off, then prints the present position (counts) of each servo
a few times a second. Move each joint through its full safe range; at the end (Ctrl-C or
`--seconds`) it prints, per servo, the range seen and the YAML for the hand driver in the
convention of `motors`: a finger's zero offset at the end of the range it starts from (the
first reading: start it open), the twist's in the middle of its range, and the limits of the
range seen, shrunk by `--margin` rad at both ends.
"""

from __future__ import annotations

import argparse
import time

from openhand_driver import control_table as ct
from openhand_driver.bus import DynamixelBus, Reading
from openhand_driver.motors import CENTRED_JOINTS, DEFAULT_IDS, JOINT_NAMES, RAD_PER_COUNT


def suggest(name: str, servo_id: int, first: int, low: int, high: int, margin: float) -> str:
    """YAML line for one joint: angle 0 at the end of the seen range nearest the first
    reading, angles growing towards the other end; for `CENTRED_JOINTS` angle 0 mid-range
    and the servo's own direction."""
    span = (high - low) * RAD_PER_COUNT
    if name in CENTRED_JOINTS:
        zero, direction = (low + high) // 2, 1
        upper = max(span / 2 - margin, 1e-3)
        lower = -upper
    else:
        zero, direction = (low, 1) if abs(first - low) <= abs(first - high) else (high, -1)
        lower, upper = margin, max(span - margin, margin + 1e-3)
    return (f"    {name}: {{id: {servo_id}, direction: {direction}, zero_offset: {zero}, "
            f"lower: {lower:.4f}, upper: {upper:.4f}}}")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--port", required=True, help="serial device or pty path")
    parser.add_argument("--baud", type=int, default=1_000_000)
    parser.add_argument("--ids", type=int, nargs="+",
                        default=[DEFAULT_IDS[n] for n in JOINT_NAMES],
                        help="servo IDs in joint order twist, pair, finger, thumb")
    parser.add_argument("--seconds", type=float, default=0.0, help="stop after this (0: Ctrl-C)")
    parser.add_argument("--margin", type=float, default=0.05, help="rad kept from each end")
    args = parser.parse_args(argv)
    names = [*JOINT_NAMES, *(f"servo{i}" for i in args.ids[len(JOINT_NAMES):])]
    seen: dict[int, list[int]] = {}
    with DynamixelBus(args.port, args.baud) as bus:
        for sid in args.ids:
            fault = bus.ping(sid) or bus.set_torque(sid, False)
            print(f"id {sid}: {fault or 'torque off'}")
        start = time.monotonic()
        try:
            while not args.seconds or time.monotonic() - start < args.seconds:
                states = bus.read_states(args.ids)
                for sid, state in states.items():
                    if isinstance(state, Reading):
                        seen.setdefault(sid, []).append(state.position)
                print("  ".join(f"{sid}: {s.position:6d}" if isinstance(s, Reading) else
                                f"{sid}: {s.kind.value}" for sid, s in states.items()),
                      flush=True)
                time.sleep(0.2)
        except KeyboardInterrupt:
            pass
        hardware = {sid: bus.read(sid, ct.HARDWARE_ERROR_STATUS)[0] for sid in seen}
    print("\n# hand_driver parameters from the ranges seen:")
    for name, sid in zip(names, args.ids, strict=False):
        if sid not in seen:
            print(f"    # {name} (id {sid}): no readings")
            continue
        values = seen[sid]
        print(suggest(name, sid, values[0], min(values), max(values), args.margin)
              + (f"  # hardware error {hardware[sid]}" if hardware.get(sid) else ""))


if __name__ == "__main__":
    main()
