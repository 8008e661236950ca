"""`python -m bringup echo TOPIC` and `python -m bringup list`: `ros2 topic echo/list` for
machines without the ROS 2 CLI (PyPI ROS wheels).

echo waits for a publisher of TOPIC, takes the type from the graph (or --type), subscribes with
a QoS every publisher matches (best effort if any publisher is best effort, transient_local if
all are, so a latched /estop is delivered), and prints each message as YAML followed by `---`.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import time
from typing import Any

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from bringup.message_yaml import message_to_yaml as own_message_to_yaml

try:  # the ROS CLI's own formatter where rosidl_runtime_py is installed (apt ROS)
    from rosidl_runtime_py import message_to_yaml as ros_message_to_yaml
except ImportError:
    ros_message_to_yaml = None

DEPTH = 10


def message_class(type_name: str) -> type:
    """The message class of `pkg/msg/Type` (or `pkg/Type`)."""
    parts = type_name.split("/")
    if len(parts) == 2:
        parts.insert(1, "msg")
    if len(parts) != 3 or not all(parts):
        raise ValueError(f"message type {type_name!r}: expected pkg/msg/Type")
    pkg, interface, name = parts
    try:
        cls = getattr(importlib.import_module(f"{pkg}.{interface}"), name)
    except (ImportError, AttributeError):
        raise ValueError(f"message type {type_name!r} is not installed") from None
    if not hasattr(cls, "get_fields_and_field_types"):
        raise ValueError(f"{type_name!r} is not a message type")
    return cls


def compatible_qos(publishers: list[Any]) -> QoSProfile:
    """A subscription QoS that matches every publisher (TopicEndpointInfo) and gets latched
    messages: reliable only if all are reliable, transient_local only if all are."""
    reliable = all(p.qos_profile.reliability == ReliabilityPolicy.RELIABLE for p in publishers)
    latched = all(p.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
                  for p in publishers)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=DEPTH,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


def to_yaml(msg: Any, truncate_length: int | None) -> str:
    if ros_message_to_yaml is not None:
        return ros_message_to_yaml(msg, truncate_length=truncate_length or None)
    return own_message_to_yaml(msg, truncate_length)


def wait_for_publishers(node: Node, topic: str, timeout: float | None) -> list[Any]:
    """The topic's publishers once there is one; TimeoutError after `timeout` s (None: never)."""
    deadline = None if timeout is None else time.monotonic() + timeout
    while True:
        publishers = node.get_publishers_info_by_topic(topic)
        if publishers:
            return publishers
        if deadline is not None and time.monotonic() > deadline:
            raise TimeoutError(f"no publisher of {topic} within {timeout:g} s")
        time.sleep(0.1)


def echo(args: argparse.Namespace) -> int:
    topic = args.topic if args.topic.startswith("/") else "/" + args.topic
    count = 1 if args.once else args.count
    node = rclpy.create_node(f"bringup_echo_{os.getpid()}", enable_rosout=False,
                             start_parameter_services=False)
    try:
        msg_type = message_class(args.type) if args.type else None
        publishers = wait_for_publishers(node, topic, args.timeout)
        if msg_type is None:
            types = sorted({p.topic_type for p in publishers})
            if len(types) != 1:
                raise ValueError(f"{topic} has publishers of several types ({', '.join(types)}); "
                                 "choose one with --type")
            msg_type = message_class(types[0])
        truncate = None if args.full_length else args.truncate_length
        received = 0

        def on_message(msg: Any) -> None:
            nonlocal received
            if count and received >= count:
                return
            received += 1
            sys.stdout.write(to_yaml(msg, truncate) + "---\n")
            sys.stdout.flush()

        node.create_subscription(msg_type, topic, on_message, compatible_qos(publishers))
        while rclpy.ok() and not (count and received >= count):
            rclpy.spin_once(node, timeout_sec=0.1)
        return 0
    except (ValueError, TimeoutError) as e:
        print(f"bringup echo: error: {e}", file=sys.stderr)
        return 1
    finally:
        node.destroy_node()


def list_topics(args: argparse.Namespace) -> int:
    """Print `topic [type, ...]` for every topic seen within --spin-time s, sorted."""
    node = rclpy.create_node(f"bringup_list_{os.getpid()}", enable_rosout=False,
                             start_parameter_services=False)
    try:
        deadline = time.monotonic() + args.spin_time
        while time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.05)
        for name, types in sorted(node.get_topic_names_and_types()):
            print(f"{name} [{', '.join(types)}]")
        return 0
    finally:
        node.destroy_node()


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m bringup", description="Inspect the ROS graph.")
    sub = p.add_subparsers(dest="command", required=True)
    e = sub.add_parser("echo", help="print a topic's messages as YAML")
    e.add_argument("topic")
    e.add_argument("--type", help="message type pkg/msg/Type (default: from the graph)")
    e.add_argument("--once", action="store_true", help="print one message and exit")
    e.add_argument("--count", type=int, default=0, help="exit after N messages (0: never)")
    e.add_argument("--timeout", type=float, default=None,
                   help="give up (exit 1) if no publisher appears within this many s")
    e.add_argument("--truncate-length", type=int, default=128,
                   help="cut strings and arrays longer than this (default 128)")
    e.add_argument("--full-length", action="store_true", help="never cut")
    e.set_defaults(run=echo)
    ls = sub.add_parser("list", help="print topics and their types")
    ls.add_argument("--spin-time", type=float, default=1.0,
                    help="s to let discovery find the graph (default 1)")
    ls.set_defaults(run=list_topics)
    return p


def main(argv: list[str]) -> int:
    args = parser().parse_args(argv)
    rclpy.init()
    try:
        return args.run(args)
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
    finally:
        rclpy.try_shutdown()
