"""What every node of the graph shares: config dataclasses as read-only ROS parameters,
diagnostics from plain status reports, service calls with a deadline, and the run loop that
ends every node with its `make_safe()`."""

from __future__ import annotations

import dataclasses
import signal
import sys
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.callback_groups import CallbackGroup
from rclpy.client import Client
from rclpy.duration import Duration
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.publisher import Publisher
from rclpy.signals import SignalHandlerOptions

from ros_support.executor import BackgroundExecutor, PoolExecutor, single_threaded
from ros_support.params import check_ranges, field_docs
from ros_support.report import StatusReport

T = TypeVar("T")


def declare(node: Node, name: str, default: Any, description: str) -> Any:
    """Declare a read-only parameter and return its value (floats also accept integers, strings
    also numbers: `-p source:=0`)."""
    lenient = isinstance(default, float | str)
    descriptor = ParameterDescriptor(description=description, read_only=True,
                                     dynamic_typing=lenient)
    value = node.declare_parameter(name, default, descriptor).value
    if isinstance(default, str):
        return str(value)
    if isinstance(default, float):
        try:
            return float(value)
        except (TypeError, ValueError):
            raise ValueError(f"parameter {name} must be a number, not {value!r}") from None
    return value


def declare_config(node: Node, cls: type[T], prefix: str = "", defaults: T | None = None) -> T:
    """Declare a read-only parameter `prefix + field` for every field of the dataclass `cls`
    (default from the field or, if given, from `defaults`; description: the field's attribute
    docstring, see `params.field_docs`); return the config.

    Floats accept integers (`-p dt:=1`), strings numbers; list fields are typed by their element
    annotation (`list[float]` -> double array, `list[int]` -> integer array, `list[str]` ->
    string array) so an empty default works. A value outside its field's `bounded` range raises
    ValueError (`params.check_ranges`).
    """
    docs = field_docs(cls)
    values: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        if defaults is not None:
            default = getattr(defaults, f.name)
        elif f.default_factory is not dataclasses.MISSING:
            default = f.default_factory()
        else:
            default = f.default
        name = prefix + f.name
        if isinstance(default, list):
            kind = next((k for element, k in _ARRAY_TYPES.items() if element in str(f.type)),
                        Parameter.Type.DOUBLE_ARRAY)
            descriptor = ParameterDescriptor(description=docs.get(f.name, ""), read_only=True)
            value = node.declare_parameter(name, kind, descriptor).value
            values[f.name] = list(default) if value is None else list(value)
        else:
            values[f.name] = declare(node, name, default, docs.get(f.name, ""))
    config = cls(**values)
    check_ranges(config, prefix)
    return config


_ARRAY_TYPES = {"[str]": Parameter.Type.STRING_ARRAY, "[int]": Parameter.Type.INTEGER_ARRAY,
                "[float]": Parameter.Type.DOUBLE_ARRAY}


def diagnostics(node: Node, reports: list[StatusReport]) -> DiagnosticArray:
    """A DiagnosticArray stamped now, one DiagnosticStatus per report."""
    msg = DiagnosticArray()
    msg.header.stamp = node.get_clock().now().to_msg()
    for r in reports:
        msg.status.append(DiagnosticStatus(
            level=bytes([r.level]), name=r.name, message=r.message, hardware_id=r.hardware_id,
            values=[KeyValue(key=k, value=v) for k, v in r.values.items()]))
    return msg


def call_service(client: Client, request: Any, timeout: float,
                 resend_after: float | None = None) -> Any | None:
    """The first reply to `request` within `timeout` s, or None (also at shutdown); the client's
    node must be spun by another thread. With `resend_after` (s), for idempotent services only,
    the request goes out again whenever that long passed without a reply: the endpoints of a
    killed server linger until their DDS lease ends (Fast DDS: 20 s), `service_is_ready` may be
    true because of them, and a request written before the restarted server matched the client
    is lost (measured here: 2 of 5 calls right after a restart)."""
    deadline = time.monotonic() + timeout
    futures = []
    try:
        while time.monotonic() < deadline and client.context.ok():
            futures.append(client.call_async(request))
            resend_at = (deadline if resend_after is None
                         else min(deadline, time.monotonic() + resend_after))
            while time.monotonic() < resend_at and client.context.ok():
                for future in futures:
                    if future.done():
                        return future.result()
                time.sleep(0.01)
        return None
    finally:
        for future in futures:
            if not future.done():
                client.remove_pending_request(future)


def wait_for_acks(node: Node, publishers: Sequence[Publisher], timeout: float) -> None:
    """Let every reliable subscriber acknowledge what `publishers` sent (up to `timeout` s each),
    so nothing is lost with them: a sample lost on the wire is resent only while its publisher
    exists. A topic not acknowledged in time is logged with the subscribers known on it (one that
    ended unseen counts until its lease runs out)."""
    for pub in publishers:
        if not pub.wait_for_all_acked(Duration(seconds=timeout)):
            names = sorted({i.node_name for i in node.get_subscriptions_info_by_topic(
                pub.topic_name)})
            node.get_logger().warning(
                f"{pub.topic_name}: not every subscriber ({', '.join(names)}) acknowledged the "
                f"last messages within {timeout:g} s; they may lack them")


def _ignore_signals() -> None:
    """Later SIGINT/SIGTERMs are ignored, so that none can cut `make_safe` short (a SIGKILLed
    multi-threaded supervisor delivers its parent-death SIGTERM once per thread the node is
    reparented through; a second Ctrl-C is no reason to leave a servo powered). SIGKILL still
    ends the process."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)


def _interrupt(signum: int, frame: Any) -> None:
    """The first SIGINT/SIGTERM ends a node's own main loop (`run`'s `loop`, in the main thread
    while its callbacks run in other threads)."""
    _ignore_signals()
    raise KeyboardInterrupt(f"signal {signum}")


STOP_POLL = 0.1
"""Longest time (s) from a SIGINT/SIGTERM to the end of a spin, when no callback is running."""


class SafeNode(Node):
    """A node `run` can start: it ends with `make_safe()`, and the callbacks of its `inline`
    groups run on the spinning thread itself (`PoolExecutor`)."""

    inline: tuple[CallbackGroup, ...] = ()
    events_executor: bool = True
    """False for a node rclpy's EventsExecutor cannot serve, which then spins on a
    SingleThreadedExecutor: rclpy 7.1.6's fails on callbacks that take the message info
    (`SystemError: null argument to internal routine`)."""

    def make_safe(self) -> None:
        """Leave what the node drives safe on exit (torque off, files complete); a node without
        hardware or files has nothing to do."""


N = TypeVar("N", bound=SafeNode)


def run(name: str, make_node: Callable[[], N], args: list[str] | None = None,
        threads: int = 1, loop: Callable[[N], int | None] | None = None,
        errors: tuple[type[Exception], ...] = ()) -> None:
    """Init, build the node, spin until SIGINT/SIGTERM or shutdown, and always end with the
    node's `make_safe()`, so no callback runs on a shut-down context. A bad port or parameter
    (or one of `errors`) while building the node exits with 1 and a one-line reason; an error
    while spinning keeps its traceback.

    Without `loop`, the main thread spins (`threads` > 1: a `PoolExecutor`, else
    `single_threaded`, an EventsExecutor unless the node cannot have one) and a signal ends
    the spin between two callbacks: one that runs (a bus transaction, a file write) completes.
    With `loop`, the node's own main loop (the env's episodes, the learner's wait for its
    training) runs in the main thread while a `BackgroundExecutor` of `threads` spins it, a
    signal raises KeyboardInterrupt in that loop, and the loop's return value is the exit code
    (None: 0)."""
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()

    def stop_spin(signum: int, frame: Any) -> None:
        _ignore_signals()
        stop.set()

    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, _interrupt if loop is not None else stop_spin)
    node = background = executor = None
    code: int | None = None
    try:
        try:
            node = make_node()
            if loop is not None:
                background = BackgroundExecutor(node, threads, node.inline, node.events_executor)
            else:
                executor = (PoolExecutor(threads, node.inline) if threads > 1
                            else single_threaded(events=node.events_executor))
        except (OSError, ValueError, ParameterException, *errors) as exc:
            print(f"{name}: {exc}", file=sys.stderr)
            raise SystemExit(1) from exc
        if loop is not None:
            code = loop(node)
        else:
            executor.add_node(node)
            while not stop.is_set() and rclpy.ok():
                executor.spin_once(timeout_sec=STOP_POLL)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.make_safe()
            if background is not None:
                background.stop()
            node.destroy_node()
        rclpy.try_shutdown()
    if code:
        raise SystemExit(code)
