"""Bus faults as values: what went wrong with which servo, for the node to act on."""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum


class FaultKind(str, Enum):
    """Kinds of failure of one servo transaction (the value is the text shown in diagnostics)."""

    TIMEOUT = "timeout"  # no status packet in time
    CORRUPT = "corrupt reply"  # CRC error or malformed status packet
    MISSING = "missing"  # no reply after every retry; left out of cycles until it answers
    WRONG_MODEL = "wrong model"
    REJECTED = "instruction rejected"  # the servo answered with an error code
    HARDWARE = "hardware error"  # Hardware Error Status latched (Alert bit); needs REBOOT
    PORT = "port error"


@dataclass(frozen=True)
class Fault:
    """One fault of one servo: its kind and a human-readable detail."""

    kind: FaultKind
    servo_id: int
    detail: str = ""

    def __str__(self) -> str:
        return f"servo {self.servo_id}: {self.kind.value}" + (f" ({self.detail})" if self.detail
                                                              else "")
