"""Health of the tracker for /diagnostics: frame rate, detection rate, latency, camera faults."""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field

OK, WARN, ERROR = bytes([0]), bytes([1]), bytes([2])  # diagnostic_msgs/DiagnosticStatus levels


@dataclass
class DiagnosticReport:
    """One status: level (OK/WARN/ERROR byte), a message and key/value figures."""

    level: bytes
    message: str
    values: dict[str, str] = field(default_factory=dict)


class TrackerStats:
    """Counts frames between reports (thread-safe); `report()` summarises and starts a window.

    The camera is in fault when no frame arrived for `frame_timeout` s (or ever).
    """

    def __init__(self, frame_timeout: float, clock=time.monotonic):
        self.frame_timeout = frame_timeout
        self._clock = clock
        self._lock = threading.Lock()
        self._window_start = clock()
        self._last_frame: float | None = None
        self._frames = self._seen = 0
        self._processing = self._latency = 0.0
        self._frames_total = self._seen_total = 0
        self._errors_total = 0
        self._last_error = ""
        self._window_error = ""
        self._camera = ""
        self._palm_angle: float | None = None
        self._filter_counts = (0, 0)

    def frame(self, visible: bool, status: str, processing: float, latency: float,
              palm_angle: float | None, filter_counts: tuple[int, int]) -> None:
        """One tracked frame: tracking time and arrival-to-publish latency, in s."""
        with self._lock:
            self._last_frame = self._clock()
            self._frames += 1
            self._frames_total += 1
            self._seen += int(visible)
            self._seen_total += int(visible)
            self._processing += processing
            self._latency += latency
            self._palm_angle = palm_angle
            self._filter_counts = filter_counts

    def error(self, text: str) -> None:
        """A camera or input problem (the message of the next report if it persists)."""
        with self._lock:
            self._errors_total += 1
            self._last_error = self._window_error = text

    def camera_opened(self, description: str) -> None:
        with self._lock:
            self._camera = description
            self._last_error = ""

    def report(self) -> DiagnosticReport:
        """Status over the window since the previous report."""
        with self._lock:
            now = self._clock()
            elapsed = max(now - self._window_start, 1e-9)
            frames, seen = self._frames, self._seen
            since = None if self._last_frame is None else now - self._last_frame
            values = {
                "frame_rate_hz": f"{frames / elapsed:.2f}",
                "detection_rate": f"{seen / frames:.3f}" if frames else "0.000",
                "latency_ms": f"{1e3 * self._latency / frames:.2f}" if frames else "",
                "processing_ms": f"{1e3 * self._processing / frames:.2f}" if frames else "",
                "seconds_since_frame": "" if since is None else f"{since:.2f}",
                "frames_total": str(self._frames_total),
                "detections_total": str(self._seen_total),
                "rejected_total": str(self._filter_counts[0]),
                "flips_corrected": str(self._filter_counts[1]),
                "errors_total": str(self._errors_total),
                "palm_angle": "" if self._palm_angle is None else f"{self._palm_angle:.4f}",
                "camera": self._camera,
                "last_error": self._last_error,
            }
            window_error, last_error = self._window_error, self._last_error
            self._window_start, self._frames, self._seen = now, 0, 0
            self._processing = self._latency = 0.0
            self._window_error = ""
        if since is None:
            return DiagnosticReport(ERROR, f"no frames yet: {last_error or 'waiting'}",
                                    values)
        if since > self.frame_timeout:
            detail = f": {last_error}" if last_error else ""
            return DiagnosticReport(ERROR, f"camera lost, no frames for {since:.1f} s{detail}",
                                    values)
        if window_error:
            return DiagnosticReport(WARN, window_error, values)
        return DiagnosticReport(OK, f"tracking at {values['frame_rate_hz']} Hz, "
                                    f"object seen in {values['detection_rate']} of frames",
                                values)
