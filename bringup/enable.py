"""`python -m bringup enable [--off]`: the operator switches the hand's torque on (or off).

Calls `/hand/enable` (std_srvs/SetBool) of the hand driver or the sim node in the graph of
ROS_DOMAIN_ID, waits for the service and its reply up to `--timeout` s and prints the reply.
This is how the hand comes back after an e-stop: releasing `/estop` leaves torque off, and the
env node waits, running no episode, until torque is on again (docs/hardware.md, "Operator:
e-stop and re-enable"). Exit code 0 if the hand did it, 1 if it refused or nothing answered.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import rclpy
from rclpy.executors import ExternalShutdownException
from std_srvs.srv import SetBool

from ros_support.executor import BackgroundExecutor
from ros_support.node import call_service
from ros_support.topics import HAND_ENABLE


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m bringup enable",
        description=f"Switch the hand's torque on (or off) through {HAND_ENABLE}.")
    p.add_argument("--off", action="store_true", help="switch torque off instead")
    p.add_argument("--timeout", type=float, default=30.0,
                   help="s to wait for the service and its reply (default 30)")
    return p


def enable(on: bool, timeout: float) -> tuple[bool, str]:
    """Call /hand/enable with `on` (rclpy initialised); (success, what to print)."""
    node = rclpy.create_node(f"bringup_enable_{os.getpid()}", enable_rosout=False,
                             start_parameter_services=False)
    executor = BackgroundExecutor(node, threads=1)
    try:
        client = node.create_client(SetBool, HAND_ENABLE)
        deadline = time.monotonic() + timeout
        if not client.wait_for_service(timeout_sec=timeout):
            return False, (f"no {HAND_ENABLE} within {timeout:g} s (is the hand driver or the sim "
                           f"running in ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID', '0')}?)")
        # idempotent, so resent while no reply comes (a request can be lost in discovery)
        reply = call_service(client, SetBool.Request(data=on),
                             max(deadline - time.monotonic(), 1.0), resend_after=2.0)
        if reply is None:
            return False, f"no reply from {HAND_ENABLE} within {timeout:g} s"
        return reply.success, reply.message
    finally:
        executor.stop()
        node.destroy_node()


def main(argv: list[str]) -> int:
    args = parser().parse_args(argv)
    if args.timeout <= 0:
        parser().error(f"--timeout must be positive, not {args.timeout:g}")
    rclpy.init()
    try:
        ok, message = enable(not args.off, args.timeout)
    except (KeyboardInterrupt, ExternalShutdownException):
        return 1
    finally:
        rclpy.try_shutdown()
    request = f"{HAND_ENABLE} {str(not args.off).lower()}"
    if ok:
        print(f"{request}: {message}")
        return 0
    print(f"bringup enable: error: {request} failed: {message}", file=sys.stderr)
    return 1
