"""Multi-turn unwrapping of a single-turn encoder reading (0..4095 counts).

Between two reads the shaft may turn by more than half a revolution, so the shortest-way
difference alone is ambiguous. The servo also reports its velocity; the unwrapper picks the
number of whole turns that brings the position change closest to velocity x elapsed time,
which stays correct however fast the shaft turns, as long as the velocity is roughly right.
"""

from __future__ import annotations

import math

from openhand_driver.motors import COUNTS_PER_REV


class Unwrapper:
    """Turns successive wrapped counts into a continuous count (float, unbounded)."""

    def __init__(self, counts_per_rev: int = COUNTS_PER_REV) -> None:
        self.counts_per_rev = counts_per_rev
        self._last_raw: int | None = None
        self.total: float = 0.0

    def reset(self, raw: int, total: float | None = None) -> None:
        """Start again from reading `raw`, calling that `total` (default: the raw value)."""
        self._last_raw = raw
        self.total = float(raw if total is None else total)

    def update(self, raw: int, velocity: float = 0.0, dt: float = 0.0) -> float:
        """Add one reading. `velocity` in counts/s over the `dt` s since the last reading."""
        if self._last_raw is None:
            self.reset(raw)
            return self.total
        n = self.counts_per_rev
        delta = (raw - self._last_raw) % n  # in [0, n)
        expected = velocity * dt
        delta += n * math.floor((expected - delta) / n + 0.5)
        self._last_raw = raw
        self.total += delta
        return self.total
