"""Health reports as plain data; the nodes turn them into diagnostic_msgs/DiagnosticStatus."""

from __future__ import annotations

from dataclasses import dataclass, field

OK, WARN, ERROR = 0, 1, 2  # DiagnosticStatus levels


@dataclass
class StatusReport:
    """One component's health: level (OK/WARN/ERROR), a message and key/values."""

    name: str
    level: int
    message: str
    hardware_id: str = ""
    values: dict[str, str] = field(default_factory=dict)
