"""QoS profiles as rosbag2 records them: the `offered_qos_profiles` YAML of a topic, and the
profile that matches every offering publisher (for recording and replaying it). ROS-free."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import yaml

DURATION_INFINITE_NS = 2**63 - 1
"""RMW_DURATION_INFINITE: rosbag2 writes it as sec 9223372036, nsec 854775807."""
YAML_DUMPER = getattr(yaml, "CSafeDumper", yaml.SafeDumper)
"""The fastest safe YAML dumper available (libyaml's when installed)."""


@dataclass(frozen=True)
class QosProfile:
    """One offered QoS profile in rosbag2's YAML form. Durations in ns."""

    history: str = "keep_last"
    """keep_last, keep_all, system_default or unknown."""
    depth: int = 10
    reliability: str = "reliable"
    """reliable, best_effort, system_default or unknown."""
    durability: str = "volatile"
    """volatile, transient_local, system_default or unknown."""
    deadline_ns: int = DURATION_INFINITE_NS
    lifespan_ns: int = DURATION_INFINITE_NS
    liveliness: str = "automatic"
    """automatic, manual_by_topic, system_default or unknown."""
    liveliness_lease_duration_ns: int = DURATION_INFINITE_NS
    avoid_ros_namespace_conventions: bool = False

    def to_dict(self) -> dict[str, Any]:
        """The profile as rosbag2 writes it (enums as lower-case names, durations sec/nsec)."""
        return {
            "history": self.history, "depth": self.depth, "reliability": self.reliability,
            "durability": self.durability, "deadline": _duration(self.deadline_ns),
            "lifespan": _duration(self.lifespan_ns), "liveliness": self.liveliness,
            "liveliness_lease_duration": _duration(self.liveliness_lease_duration_ns),
            "avoid_ros_namespace_conventions": self.avoid_ros_namespace_conventions,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> QosProfile:
        """Inverse of `to_dict`; also reads the integer enums of older rosbag2 versions."""
        names = {"history": ("system_default", "keep_last", "keep_all", "unknown"),
                 "reliability": ("system_default", "reliable", "best_effort", "unknown"),
                 "durability": ("system_default", "transient_local", "volatile", "unknown"),
                 "liveliness": ("system_default", "automatic", "", "manual_by_topic",
                                "unknown")}

        def enum(key: str) -> str:
            value = d.get(key, getattr(cls, key))
            return names[key][value] if isinstance(value, int) else str(value).lower()

        def ns(key: str) -> int:
            v = d.get(key)
            return DURATION_INFINITE_NS if v is None else int(v["sec"]) * 10**9 + int(v["nsec"])

        return cls(enum("history"), int(d.get("depth", 0)), enum("reliability"),
                   enum("durability"), ns("deadline"), ns("lifespan"), enum("liveliness"),
                   ns("liveliness_lease_duration"),
                   bool(d.get("avoid_ros_namespace_conventions", False)))


def _duration(ns: int) -> dict[str, int]:
    return {"sec": ns // 10**9, "nsec": ns % 10**9}


def qos_yaml(profiles: Sequence[QosProfile]) -> str:
    """The `offered_qos_profiles` channel metadata: a YAML list of profiles."""
    return yaml.dump([p.to_dict() for p in profiles], Dumper=YAML_DUMPER, sort_keys=False)


def parse_qos_yaml(text: str) -> list[QosProfile]:
    """Inverse of `qos_yaml` (an empty string gives an empty list)."""
    return [QosProfile.from_dict(d) for d in yaml.safe_load(text) or []]


def adapted_qos(offers: Sequence[QosProfile], depth: int = 100) -> QosProfile:
    """The QoS that matches every offering publisher: a recorder subscribes with it, a replay
    publishes with it.

    Reliable and transient_local only if every publisher offers it (a reliable subscription
    does not match a best-effort publisher); keep_last with `depth` (a queue for bursts).
    """
    if not offers:
        return QosProfile(depth=depth)
    reliable = all(q.reliability == "reliable" for q in offers)
    latched = all(q.durability == "transient_local" for q in offers)
    return QosProfile(depth=max(depth, *(q.depth for q in offers)),
                      reliability="reliable" if reliable else "best_effort",
                      durability="transient_local" if latched else "volatile")
