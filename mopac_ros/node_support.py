"""What the mopac_ros nodes share: config dataclasses as ROS parameters (one read-only parameter
per field, its default the field's default, its description the field's docstring), and an
executor spinning beside the node's own loop."""

from __future__ import annotations

import ast
import dataclasses
import inspect
import itertools
import textwrap
import threading
from functools import cache
from typing import Any, TypeVar

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter

from openhand_driver.executor import PoolExecutor

T = TypeVar("T")


@cache
def field_docs(cls: type) -> dict[str, str]:
    """{field: docstring} from the class source (attribute docstrings are not kept at runtime)."""
    try:
        tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    except (OSError, TypeError):
        return {}
    docs: dict[str, str] = {}
    body = tree.body[0].body if tree.body and isinstance(tree.body[0], ast.ClassDef) else []
    for stmt, after in itertools.pairwise(body):
        if (isinstance(stmt, ast.AnnAssign) and isinstance(stmt.target, ast.Name)
                and isinstance(after, ast.Expr) and isinstance(after.value, ast.Constant)
                and isinstance(after.value.value, str)):
            docs[stmt.target.id] = " ".join(after.value.value.split())
    return docs


def _default(f: dataclasses.Field) -> Any:
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return f.default


def declare_config(node: Node, cls: type[T], prefix: str = "") -> T:
    """Declare `prefix + field` for every field of the dataclass `cls`; return the config.

    Floats accept integers (`-p dt:=1`); list fields are typed by their element annotation
    (`list[float]` -> double array, `list[str]` -> string array) so an empty default works.
    """
    docs = field_docs(cls)
    values: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        default = _default(f)
        descriptor = ParameterDescriptor(description=docs.get(f.name, ""), read_only=True,
                                         dynamic_typing=isinstance(default, float))
        name = prefix + f.name
        if isinstance(default, list):
            kind = (Parameter.Type.STRING_ARRAY if "str" in str(f.type)
                    else Parameter.Type.DOUBLE_ARRAY)
            value = node.declare_parameter(name, kind, descriptor).value
            value = list(default) if value is None else list(value)
        else:
            value = node.declare_parameter(name, default, descriptor).value
        if isinstance(default, float):
            try:
                value = float(value)
            except (TypeError, ValueError):
                raise ValueError(f"parameter {name} must be a number, not {value!r}") from None
        values[f.name] = value
    return cls(**values)


class BackgroundExecutor:
    """An executor spun by a thread until `stop()`, beside the node's own loop: callbacks on
    that thread (`threads` = 1: no hand-over to a pool, the least latency, for nodes whose
    callbacks never block) or on a `PoolExecutor` of `threads` threads. `stop` joins the
    thread before shutting the executor down, so no callback is scheduled into a closed pool."""

    def __init__(self, node: Node, threads: int = 3):
        self.executor = (SingleThreadedExecutor() if threads == 1
                         else PoolExecutor(num_threads=threads))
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
