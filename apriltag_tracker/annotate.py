"""The debug image: each detected tag's outline, id and axes drawn on the detection image."""

from __future__ import annotations

import cv2
import numpy as np

from apriltag_tracker.detector import TagObservation

_OUTLINE = (0, 255, 0)
_TEXT = (0, 0, 255)


def annotate(gray: np.ndarray, observations: list[TagObservation],
             camera_params: tuple[float, float, float, float], tag_size: float,
             visible: bool) -> np.ndarray:
    """A BGR copy of `gray` with outlines, ids and tag axes (x red, y green, z blue)."""
    canvas = cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR)
    fx, fy, cx, cy = camera_params
    k = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    for obs in observations:
        cv2.polylines(canvas, [np.round(obs.corners).astype(np.int32)], True, _OUTLINE, 2)
        corner = obs.corners[0]
        cv2.putText(canvas, f"id {obs.tag_id}", (int(corner[0]), int(corner[1]) - 6),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.5, _TEXT, 1, cv2.LINE_AA)
        rvec = cv2.Rodrigues(obs.pose[:3, :3])[0]
        cv2.drawFrameAxes(canvas, k, None, rvec, obs.pose[:3, 3], tag_size * 0.75, 2)
    label = "object visible" if visible else "object not seen"
    cv2.putText(canvas, label, (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.6,
                _OUTLINE if visible else _TEXT, 2, cv2.LINE_AA)
    return canvas
