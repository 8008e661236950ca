"""`python -m bringup.domain_check [--wait S] NAME...`: which of the node NAMEs are already on
this ROS domain (the environment's ROS_DOMAIN_ID and discovery settings). Prints them, one a line,
and exits 1 as soon as one shows up; exits 0 when none did within the wait. The supervisor runs
it, with the environment its nodes get, before starting a graph (a second graph on a domain would
command the first one's hand)."""

from __future__ import annotations

import argparse
import sys
import time

import rclpy

POLL = 0.1  # s between looks at the graph


def present(names: list[str], wait: float) -> list[str]:
    """Those of `names` that a node of this domain has, seen within `wait` s (sorted)."""
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("bringup_domain_check", context=context, enable_rosout=False,
                             start_parameter_services=False)
    try:
        deadline = time.monotonic() + wait
        while True:
            found = sorted(set(names) & set(node.get_node_names()))
            if found or time.monotonic() >= deadline:
                return found
            time.sleep(POLL)
    finally:
        node.destroy_node()
        context.try_shutdown()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bringup.domain_check", description=__doc__)
    parser.add_argument("names", nargs="+", metavar="NAME", help="ROS node names to look for")
    parser.add_argument("--wait", type=float, default=2.0, metavar="S",
                        help="s to wait for discovery when none is found (default 2)")
    args = parser.parse_args(argv)
    found = present(args.names, args.wait)
    for name in found:
        print(name)
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main())
