"""ROS messages as YAML, the way `ros2 topic echo` shows them (ROS-free: only the message's own
`get_fields_and_field_types`). Sequences of numbers are written inline: `position: [0.1, 0.2]`.
"""

from __future__ import annotations

import array
from typing import Any

import yaml

TRUNCATED = "..."


class _Inline(list):
    """A list written in flow style."""


class _Dumper(yaml.SafeDumper):
    pass


_Dumper.add_representer(
    _Inline, lambda d, data: d.represent_sequence("tag:yaml.org,2002:seq", data, flow_style=True))


def to_data(value: Any, truncate_length: int | None = 128) -> Any:
    """Plain Python data of a message (dicts in field order), strings and sequences longer than
    `truncate_length` cut there and marked with "..." (None: never cut)."""
    if hasattr(value, "get_fields_and_field_types"):
        return {name: to_data(getattr(value, name), truncate_length)
                for name in value.get_fields_and_field_types()}
    if isinstance(value, (bytes, bytearray)):  # byte fields
        value = list(value)
        if len(value) == 1:
            return value[0]
    if isinstance(value, str):
        if truncate_length is not None and len(value) > truncate_length:
            return value[:truncate_length] + TRUNCATED
        return value
    if hasattr(value, "tolist") and not hasattr(value, "__len__"):  # numpy scalars
        return value.tolist()
    if isinstance(value, (list, tuple, array.array)) or hasattr(value, "tolist"):  # or numpy
        cut = truncate_length is not None and len(value) > truncate_length
        part = value[:truncate_length] if cut else value  # cut first: images are large
        part = part.tolist() if hasattr(part, "tolist") else part
        items = [to_data(v, truncate_length) for v in part]
        numbers = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in items)
        if cut:
            items.append(TRUNCATED)
        return _Inline(items) if numbers else items
    return value


def message_to_yaml(msg: Any, truncate_length: int | None = 128) -> str:
    """The message as a YAML document (no `---`), ending in a newline."""
    return yaml.dump(to_data(msg, truncate_length), Dumper=_Dumper, sort_keys=False,
                     default_flow_style=False, allow_unicode=True, width=1 << 30)
