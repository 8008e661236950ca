"""Labelled segments in a flat float64 vector: the layout of `/mopac/observation`, `/mopac/action`
and `/mopac/transition` (std_msgs/Float64MultiArray).

A message carries one `MultiArrayDimension` per segment, in order: `label` is the segment's name,
`size` its length, `stride` the offset just past its end. `data_offset` is 0. So
`ros2 topic echo /mopac/transition` shows names and sizes next to the numbers, and any reader can
split the vector without this module.

This module is ROS-free: it converts between a dict of arrays and (labels, sizes, data); the
nodes build the message from that.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

TRANSITION = ("obs", "action", "reward", "next_obs", "terminated", "truncated", "step",
              "episode", "evaluation", "valid")
"""Segments of a `/mopac/transition`. `evaluation` is 1.0 in a deterministic evaluation episode;
`valid` is 0.0 when the step must not be learned from (no action arrived in time and the hand
was held still)."""
OBSERVATION = ("obs", "step", "episode", "evaluation")
ACTION = ("action", "step")


class SegmentError(ValueError):
    """A message whose layout does not match what the reader expects."""


@dataclass(frozen=True)
class Packed:
    """A flat vector and its segment table, ready for a Float64MultiArray."""

    labels: tuple[str, ...]
    sizes: tuple[int, ...]
    data: np.ndarray  # float64, shape (sum(sizes),)


def pack(segments: Mapping[str, float | Sequence[float] | np.ndarray]) -> Packed:
    """Flatten named scalars/arrays (in insertion order) into one float64 vector."""
    parts = [np.atleast_1d(np.asarray(v, dtype=np.float64)).ravel() for v in segments.values()]
    return Packed(tuple(segments), tuple(p.size for p in parts),
                  np.concatenate(parts) if parts else np.zeros(0))


def unpack(labels: Sequence[str], sizes: Sequence[int], data: Sequence[float] | np.ndarray,
           expected: Sequence[str] | None = None,
           expected_sizes: Mapping[str, int] | None = None) -> dict[str, np.ndarray]:
    """Split `data` by the segment table; check it against what the reader expects.

    Raises SegmentError for a table that does not add up to `len(data)`, a missing expected
    segment, a segment of the wrong size, or a non-finite number.
    """
    data = np.asarray(data, dtype=np.float64)
    if len(labels) != len(sizes):
        raise SegmentError(f"{len(labels)} labels but {len(sizes)} sizes")
    if sum(sizes) != data.size:
        raise SegmentError(f"segment sizes add up to {sum(sizes)}, data has {data.size} values")
    if not np.all(np.isfinite(data)):
        raise SegmentError("non-finite value in message")
    out: dict[str, np.ndarray] = {}
    offset = 0
    for label, size in zip(labels, sizes):
        out[label] = data[offset:offset + size]
        offset += size
    missing = [name for name in expected or () if name not in out]
    if missing:
        raise SegmentError(f"missing segment(s) {missing}; message has {list(out)}")
    for name, size in (expected_sizes or {}).items():
        if name in out and out[name].size != size:
            raise SegmentError(f"segment {name!r} has {out[name].size} values, expected {size}")
    return out


def to_msg(packed: Packed):
    """A std_msgs/Float64MultiArray for `packed` (imports std_msgs lazily)."""
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension

    msg = Float64MultiArray()
    end = 0
    for label, size in zip(packed.labels, packed.sizes):
        end += size
        msg.layout.dim.append(MultiArrayDimension(label=label, size=size, stride=end))
    msg.data = packed.data.tolist()
    return msg


def from_msg(msg, expected: Sequence[str] | None = None,
             expected_sizes: Mapping[str, int] | None = None) -> dict[str, np.ndarray]:
    """Segments of a std_msgs/Float64MultiArray (or anything with its fields, e.g. a rosbags
    or mcap-ros2 decoded message)."""
    dims = list(msg.layout.dim)
    return unpack([d.label for d in dims], [int(d.size) for d in dims], msg.data, expected,
                  expected_sizes)
