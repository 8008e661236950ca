"""rclpy's MultiThreadedExecutor without its busy loop, for every node that needs more than one
callback thread.

rclpy 7.1 (Jazzy) keeps each ready callback as a task that it yields again until a pool thread
has started it (ros2/rclpy#1452, fixed upstream by ros2/rclpy#1547). The spinning thread hands
the same task to the pool over and over, holding the GIL the pool threads need to start it:
measured here, the env node (300 sensor messages/s) used 95 % of a core and its action latency
p50 was 25 ms. `PoolExecutor` hands a callback over once and waits (GIL released) until a pool
thread has picked it up; with a fixed rclpy it behaves the same.

Callbacks of the groups given as `inline` run on the spinning thread itself, without the
hand-over (for short, latency-critical callbacks such as the learner's acting).

`single_threaded` is the executor of a node whose callbacks run one at a time on the spinning
thread: rclpy's EventsExecutor (rclpy 7.1.4 or newer), which woke the env node for its sensor
messages at 0.37x SingleThreadedExecutor's CPU and the hand driver's cycle at 0.63x
(docs/benchmarks.md, "The graph's CPU while the hand stands still"). `MOPAC_ROS_EXECUTOR=single`
selects SingleThreadedExecutor instead (an older rclpy, or to rule the executor out).

`BackgroundExecutor` spins an executor in a thread beside a node's own loop (the env node's
control loop, the learner's wait for its training process).
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable, Iterable

from rclpy.callback_groups import CallbackGroup
from rclpy.context import Context
from rclpy.executors import (
    ConditionReachedException,
    Executor,
    ExternalShutdownException,
    MultiThreadedExecutor,
    ShutdownException,
    SingleThreadedExecutor,
    TimeoutException,
)
from rclpy.node import Node

# The longest the spinning thread waits for a pool thread to pick a callback up (s). Only reached
# when every pool thread is busy; the callback stays queued and runs when one is free.
PICKUP_WAIT = 0.1

EXECUTOR_VARIABLE = "MOPAC_ROS_EXECUTOR"
"""Environment variable choosing the single-threaded executor: events (default) or single."""


def single_threaded(context: Context | None = None, events: bool = True) -> Executor:
    """rclpy's EventsExecutor, or its SingleThreadedExecutor where `events` is False (a node the
    EventsExecutor cannot serve) or MOPAC_ROS_EXECUTOR=single. Raises ValueError for another
    value of the variable, or when this rclpy has no EventsExecutor (before 7.1.4)."""
    choice = os.environ.get(EXECUTOR_VARIABLE, "events")
    if choice not in ("events", "single"):
        raise ValueError(f"{EXECUTOR_VARIABLE} must be events or single, not {choice!r}")
    if choice == "single" or not events:
        return SingleThreadedExecutor(context=context)
    try:
        from rclpy.experimental import EventsExecutor
    except ImportError as exc:
        raise ValueError(f"this rclpy has no EventsExecutor (rclpy 7.1.4 or newer has it): "
                         f"update rclpy, or set {EXECUTOR_VARIABLE}=single") from exc
    return EventsExecutor(context=context)


class PoolExecutor(MultiThreadedExecutor):
    """A MultiThreadedExecutor that submits each ready callback once, and runs the callbacks of
    the `inline` groups on the spinning thread."""

    def __init__(self, num_threads: int | None = None, inline: Iterable[CallbackGroup] = (),
                 *, context: Context | None = None) -> None:
        super().__init__(num_threads=num_threads, context=context)
        self.inline = list(inline)

    def _spin_once_impl(self, timeout_sec: float | None = None,
                        wait_condition: Callable[[], bool] = lambda: False) -> None:
        self._raise_finished()
        try:
            handler, entity, _node = self.wait_for_ready_callbacks(
                timeout_sec, None, wait_condition)
        except (ExternalShutdownException, ShutdownException, TimeoutException,
                ConditionReachedException):
            return
        if entity is not None and any(entity.callback_group is g for g in self.inline):
            handler()
            handler.result()  # a callback's exception ends the spin, as in rclpy
            return
        picked_up = threading.Event()

        def run() -> None:
            picked_up.set()
            handler()

        self._executor.submit(run)
        self._futures.append(handler)  # the task: it holds what the callback raised
        picked_up.wait(PICKUP_WAIT)
        self._raise_finished()

    def _raise_finished(self) -> None:
        """Forget finished pool callbacks; re-raise the first exception one of them raised."""
        for task in [t for t in self._futures if t.done()]:
            self._futures.remove(task)
            task.result()


class BackgroundExecutor:
    """An executor spun by a thread until `stop()`, beside the node's own loop: callbacks on
    that thread (`threads` = 1: `single_threaded(events=events)`, no hand-over to a pool, the
    least latency, for nodes whose callbacks never block; `inline` is then moot, every callback
    is inline) or on a `PoolExecutor` of `threads` threads, except the `inline` callback groups,
    which run on the spinning thread. `stop` joins the thread before shutting the executor
    down, so no callback is scheduled into a closed pool."""

    def __init__(self, node: Node, threads: int = 3, inline: Iterable[CallbackGroup] = (),
                 events: bool = True):
        self.executor = (single_threaded(events=events) if threads == 1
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
