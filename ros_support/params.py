"""Config dataclass fields that carry their own description (shown as the ROS parameter's) and
optionally their valid range.

A field's description is the string literal right below it (an attribute docstring, which Python
does not keep at runtime; `field_docs` reads it from the source). A range,
`bounded(default, low=..., high=...)`, is checked by `check_ranges`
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


def bounded(default: Any, low: float | None = None, high: float | None = None) -> Any:
    """A dataclass field with a default and the inclusive range [low, high] of its values (in
    the field's units)."""
    return field(default=default, metadata={"low": low, "high": high})


def check_ranges(config: Any, prefix: str = "") -> None:
    """Raise ValueError, naming the parameter `prefix + field`, its range and its description,
    for a field of the dataclass instance `config` outside its `bounded` range."""
    for f in dataclasses.fields(config):
        low, high = f.metadata.get("low"), f.metadata.get("high")
        if low is None and high is None:
            continue
        low, high = -math.inf if low is None else low, math.inf if high is None else high
        value = getattr(config, f.name)
        if not low <= value <= high:
            raise ValueError(f"parameter {prefix}{f.name} must be within {low:g} to {high:g}, "
                             f"not {value:g} ({field_docs(type(config)).get(f.name, '')})")


@cache
def field_docs(cls: type) -> dict[str, str]:
    """{field: description} of the dataclass `cls`, from the attribute docstrings in its source
    (whitespace runs joined to one space)."""
    try:
        tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    except (OSError, TypeError):
        return {}
    body = tree.body[0].body if isinstance(tree.body[0], ast.ClassDef) else []
    return {stmt.target.id: " ".join(after.value.value.split())
            for stmt, after in itertools.pairwise(body)
            if isinstance(stmt, ast.AnnAssign) and isinstance(stmt.target, ast.Name)
            and isinstance(after, ast.Expr) and isinstance(after.value, ast.Constant)
            and isinstance(after.value.value, str)}
