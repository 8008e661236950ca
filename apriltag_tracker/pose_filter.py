"""Plausibility filter for tracked poses (jumps, ambiguity flips) and the unwrapped palm angle."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from apriltag_tracker.transforms import rotation_angle_between


@dataclass
class PoseFilterConfig:
    """Limits on how far the object can move between accepted frames."""

    max_speed: float = 1.0
    """Largest plausible object speed (m/s)."""
    max_angular_speed: float = 6.0
    """Largest plausible object angular speed (rad/s)."""
    position_margin: float = 0.01
    """Jump always allowed on top of `max_speed * dt` (m), for pose noise."""
    angle_margin: float = 0.25
    """Rotation always allowed on top of `max_angular_speed * dt` (rad), for pose noise."""
    reacquire_after: int = 5
    """After this many rejected frames in a row the filter starts over from the new pose."""
    forget_after: float = 1.0
    """Without an accepted pose for this long (s) the next pose is taken as a fresh start."""


@dataclass
class FilterResult:
    """Outcome of one update: the accepted pose or None, and why."""

    pose: np.ndarray | None
    status: str
    """accepted | flip_corrected | rejected | reacquired | started"""


@dataclass
class PoseFilter:
    """Accepts a pose only if it is reachable from the last accepted one.

    Each update offers the best pose and, when the planar ambiguity leaves one, the other
    solution. The first candidate within the limits wins; taking the second solution because
    the best one jumped corrects a flip. Several rejections in a row mean the track
    itself is stale (the object really moved while unseen), so the filter restarts.
    """

    config: PoseFilterConfig = field(default_factory=PoseFilterConfig)
    last_pose: np.ndarray | None = None
    last_stamp: float = -math.inf
    rejections_in_row: int = 0
    rejected_total: int = 0
    flips_corrected: int = 0

    def reset(self) -> None:
        """Forget the track (e.g. at a new episode)."""
        self.last_pose, self.last_stamp, self.rejections_in_row = None, -math.inf, 0

    def update(self, candidates: list[np.ndarray], stamp: float) -> FilterResult:
        """Filter this frame's candidate poses (4x4, best first) taken at `stamp` (s)."""
        if not candidates:
            raise ValueError("update needs at least one candidate pose")
        dt = stamp - self.last_stamp
        if self.last_pose is None or dt > self.config.forget_after or dt < 0.0:
            return self._accept(candidates[0], stamp, "started")
        max_move = self.config.position_margin + self.config.max_speed * dt
        max_turn = self.config.angle_margin + self.config.max_angular_speed * dt
        for index, candidate in enumerate(candidates):
            moved = float(np.linalg.norm(candidate[:3, 3] - self.last_pose[:3, 3]))
            turned = rotation_angle_between(self.last_pose[:3, :3], candidate[:3, :3])
            if moved <= max_move and turned <= max_turn:
                if index > 0:
                    self.flips_corrected += 1
                return self._accept(candidate, stamp,
                                    "flip_corrected" if index > 0 else "accepted")
        self.rejected_total += 1
        self.rejections_in_row += 1
        if self.rejections_in_row >= self.config.reacquire_after:
            return self._accept(candidates[0], stamp, "reacquired")
        return FilterResult(None, "rejected")

    def _accept(self, pose: np.ndarray, stamp: float, status: str) -> FilterResult:
        self.last_pose, self.last_stamp, self.rejections_in_row = pose, stamp, 0
        return FilterResult(pose, status)


class PalmAngleUnwrapper:
    """Continuous angle (rad) of the object about the palm axis, across any number of turns.

    The angle is that of `reference` (a direction fixed in the object frame) projected onto the
    plane normal to `axis` (a direction in the frame the poses are given in, the palm frame),
    measured right-handed about `axis`. A pure rotation of the object by theta about the axis
    changes it by exactly theta. Samples must be less than half a turn apart to unwrap.
    """

    def __init__(self, axis: list[float] | np.ndarray = (0.0, 0.0, 1.0),
                 reference: list[float] | np.ndarray = (1.0, 0.0, 0.0),
                 min_projection: float = 0.2):
        self.axis = _unit(axis, "palm axis")
        self.reference = _unit(reference, "reference direction")
        helper = np.eye(3)[int(np.argmin(np.abs(self.axis)))]
        self._e1 = _unit(np.cross(self.axis, np.cross(helper, self.axis)), "basis")
        self._e2 = np.cross(self.axis, self._e1)
        self.min_projection = min_projection
        self.angle: float | None = None
        self._last_wrapped = 0.0

    def reset(self) -> None:
        """Start a new unwrapped sequence at the next sample."""
        self.angle = None

    def wrapped_angle(self, rotation: np.ndarray) -> float | None:
        """Angle in (-pi, pi] of one orientation (3x3), or None if the reference is too close
        to the axis (its projection shorter than `min_projection`) to define it."""
        v = rotation @ self.reference
        a, b = float(v @ self._e1), float(v @ self._e2)
        if math.hypot(a, b) < self.min_projection:
            return None
        return math.atan2(b, a)

    def update(self, rotation: np.ndarray) -> float | None:
        """The unwrapped angle after this orientation (unchanged if it is undefined)."""
        wrapped = self.wrapped_angle(rotation)
        if wrapped is None:
            return self.angle
        if self.angle is None:
            self.angle = wrapped
        else:
            step = (wrapped - self._last_wrapped + math.pi) % (2.0 * math.pi) - math.pi
            self.angle += step
        self._last_wrapped = wrapped
        return self.angle


def _unit(vector: list[float] | np.ndarray, name: str) -> np.ndarray:
    v = np.asarray(vector, dtype=float).reshape(3)
    norm = float(np.linalg.norm(v))
    if not math.isfinite(norm) or norm < 1e-9:
        raise ValueError(f"{name} must be a non-zero 3-vector, got {v.tolist()}")
    return v / norm
