"""Config dataclass fields that carry their own description (shown as the ROS parameter's)."""

from __future__ import annotations

from dataclasses import field
from typing import Any


def param(default: Any, doc: str) -> Any:
    """A dataclass field with a default and a one-line description (units first)."""
    return field(default=default, metadata={"doc": doc})
