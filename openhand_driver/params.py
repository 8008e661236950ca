"""Config dataclass fields that carry their own description (shown as the ROS parameter's).

A field's description is its `param(default, doc)` metadata or, for a plain field, the string
literal right below it (an attribute docstring, which Python does not keep at runtime).
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import itertools
import textwrap
from dataclasses import field
from functools import cache
from typing import Any


def param(default: Any, doc: str) -> Any:
    """A dataclass field with a default and a one-line description (units first)."""
    return field(default=default, metadata={"doc": doc})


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
