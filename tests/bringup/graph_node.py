"""A small node for bringup's tests: publishes or listens on a String topic and writes each
stop signal it gets to a shared file, so a test can read the order in which nodes were stopped.

    python -m tests.bringup.graph_node --ros-args -p publish:=/t -p stop_file:=/tmp/stops.txt

The node's name comes from the environment (BRINGUP_TEST_NODE), as a profile's `env` gives it.
"""

from __future__ import annotations

import os
import signal
import sys

import rclpy
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import String


class GraphNode(Node):
    def __init__(self) -> None:
        super().__init__(os.environ.get("BRINGUP_TEST_NODE", "graph_node"))
        p = {name: self.declare_parameter(name, default).value for name, default in (
            ("publish", ""), ("subscribe", ""), ("rate", 10.0), ("exit_after", 0),
            ("stop_file", ""), ("ignore_signals", False), ("label", ""))}
        self.p = p
        self.heard = 0
        self.stop_signal = ""
        if p["publish"]:
            pub = self.create_publisher(String, p["publish"], 10)
            self.create_timer(1.0 / p["rate"], lambda: pub.publish(String(data=self.get_name())))
        if p["subscribe"]:
            self.create_subscription(String, p["subscribe"], self.on_message, 10)
        print(f"up: label={p['label']!r} use_sim_time="
              f"{self.get_parameter('use_sim_time').value}", flush=True)

    def on_message(self, msg: String) -> None:
        self.heard += 1
        if self.heard == 1 or self.heard % 20 == 0:
            self.get_logger().info(f"heard {self.heard}: {msg.data}")

    def done(self) -> bool:
        return bool(self.stop_signal) or 0 < self.p["exit_after"] <= self.heard

    def on_signal(self, signum: int, frame: object) -> None:
        self.stop_signal = signal.Signals(signum).name
        if self.p["stop_file"]:
            with open(self.p["stop_file"], "a") as f:
                f.write(f"{self.get_name()} {self.stop_signal}\n")


def main() -> None:
    rclpy.init(args=sys.argv, signal_handler_options=SignalHandlerOptions.NO)
    node = GraphNode()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_IGN if node.p["ignore_signals"] else node.on_signal)
    while not node.done():
        rclpy.spin_once(node, timeout_sec=0.05)
    print(f"exiting after {node.stop_signal or f'{node.heard} messages'}", flush=True)
    node.destroy_node()
    rclpy.shutdown()


if __name__ == "__main__":
    main()
