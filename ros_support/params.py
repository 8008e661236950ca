"""Config dataclass fields that carry their own description (shown as the ROS parameter's) and
optionally their valid range.

A field's description is its `param(default, doc)` metadata or, for a plain field, the string
literal right below it (an attribute docstring, which Python does not keep at runtime). A range,
`param(default, doc, low=..., high=...)`, is checked by `check_ranges`
(`ros_support.node.declare_config` does, for every node's parameters).
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import itertools
import math
import textwrap
from dataclasses import field
from functools import cache
from typing import Any


def param(default: Any, doc: str, low: float | None = None, high: float | None = None) -> Any:
    """A dataclass field with a default, a one-line description (units first) and optionally
    the inclusive range [low, high] of its values (in the field's units)."""
    return field(default=default, metadata={"doc": doc, "low": low, "high": high})


def check_ranges(config: Any, prefix: str = "") -> None:
    """Raise ValueError, naming the parameter `prefix + field`, its range and its description,
    for a field of the dataclass instance `config` outside its `param` range."""
    for f in dataclasses.fields(config):
        low, high = f.metadata.get("low"), f.metadata.get("high")
        if low is None and high is None:
            continue
        low, high = -math.inf if low is None else low, math.inf if high is None else high
        value = getattr(config, f.name)
        if not low <= value <= high:
            raise ValueError(f"parameter {prefix}{f.name} must be within {low:g} to {high:g}, "
                             f"not {value:g} ({f.metadata['doc']})")


@cache
def field_docs(cls: type) -> dict[str, str]:
    """{field: description} of the dataclass `cls`: `param` metadata, else attribute
    docstrings read from the class source."""
    docs: dict[str, str] = {}
    try:
        tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    except (OSError, TypeError):
        tree = None
    body = tree.body[0].body if tree and isinstance(tree.body[0], ast.ClassDef) else []
    for stmt, after in itertools.pairwise(body):
        if (isinstance(stmt, ast.AnnAssign) and isinstance(stmt.target, ast.Name)
                and isinstance(after, ast.Expr) and isinstance(after.value, ast.Constant)
                and isinstance(after.value.value, str)):
            docs[stmt.target.id] = " ".join(after.value.value.split())
    for f in dataclasses.fields(cls):
        if "doc" in f.metadata:
            docs[f.name] = f.metadata["doc"]
    return docs
