"""An executor spinning beside a node's own loop (the env node's control loop, the learner's
acting). Config parameters: `openhand_driver.node_support.declare_config`."""

from __future__ import annotations

import threading
from collections.abc import Iterable

from rclpy.callback_groups import CallbackGroup
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from openhand_driver.executor import PoolExecutor


class BackgroundExecutor:
    """An executor spun by a thread until `stop()`, beside the node's own loop: callbacks on
    that thread (`threads` = 1: no hand-over to a pool, the least latency, for nodes whose
    callbacks never block) or on a `PoolExecutor` of `threads` threads, except the `inline`
    callback groups, which run on the spinning thread. `stop` joins the thread before shutting
    the executor down, so no callback is scheduled into a closed pool."""

    def __init__(self, node: Node, threads: int = 3, inline: Iterable[CallbackGroup] = ()):
        self.executor = (SingleThreadedExecutor() if threads == 1
                         else PoolExecutor(num_threads=threads, inline=inline))
        self.executor.add_node(node)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, name="ros-executor", daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while not self._stop.is_set() and self.executor.context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception:
                if self.executor.context.ok():  # a real error, not a shutdown race (Ctrl-C)
                    raise
                return

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=10.0)
        self.executor.shutdown()
