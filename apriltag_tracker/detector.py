"""AprilTag detection (pupil-apriltags) and tag pose with both solutions of the planar ambiguity.

Frames (all right-handed, metres):
- camera: the OpenCV optical frame, x right in the image, y down, z forward along the view.
  Pixel centres are at integer coordinates.
- tag: origin at the centre of the black square, x to the right of the printed tag, y up,
  z out of the printed face (towards a viewer who reads it); corners (+-s/2, +-s/2, 0).
  pupil-apriltags' own tag frame is this one turned 180 degrees about y (its x points left,
  z into the face).
- object: the tracked body; `tag_in_object` (4x4, per tag id) places each tag on it. With the
  default identity the object frame is the tag frame.

pupil-apriltags finds and decodes the quads; the corners are then refined by fitting lines to
the tag's outer edges (about ten times more precise than the raw corners on synthetic frames),
and the pose comes from OpenCV's IPPE for squares, which returns both solutions of the
planar ambiguity so the pose filter can pick the one consistent with the track (a "flip" is
the wrong one of the two).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
import pupil_apriltags

from apriltag_tracker.transforms import make_pose

FAMILIES = ("tag36h11", "tag25h9", "tag16h5", "tagCircle21h7", "tagCircle49h12",
            "tagCustom48h12", "tagStandard41h12", "tagStandard52h13")
"""The families pupil-apriltags can detect."""


@dataclass
class DetectorConfig:
    """What to detect and how; the fields are also the tracker node's parameters."""

    family: str = "tag36h11"
    """AprilTag family (one family; pupil-apriltags registers only one per string)."""
    tag_ids: list[int] = field(default_factory=lambda: [0])
    """Ids of the object's tags; other ids are ignored. Empty: any id of the family."""
    tag_size: float = 0.04
    """Edge of the black square (m)."""
    quad_decimate: float = 2.0
    """Quad search on an image decimated by this factor (faster; edges refined at full size)."""
    nthreads: int = 1
    """Detector threads."""
    quad_sigma: float = 0.8
    """Gaussian blur (px) before the quad search; sensor noise otherwise makes many spurious
    quads (4x slower on noisy frames); 0 turns it off."""
    decode_sharpening: float = 0.25
    """Sharpening of the decoded image (helps small tags)."""
    min_decision_margin: float = 20.0
    """Detections with a lower decode margin are ignored (spurious quads)."""
    refine_corners: bool = True
    """Refine the four corners by edge line fits before pose estimation."""
    ambiguity_px: float = 1.0
    """The second IPPE solution is kept when its RMS reprojection error (px) is below this."""


@dataclass
class TagObservation:
    """One detected tag: corners in the image and T_camera_tag (both ambiguous solutions)."""

    tag_id: int
    corners: np.ndarray
    """(4, 2) pixels, in the tag frame's order (-x+y), (+x+y), (+x-y), (-x-y): top-left,
    top-right, bottom-right, bottom-left of the printed tag."""
    pose: np.ndarray
    """T_camera_tag (4x4) of the solution with the lowest reprojection error."""
    error_px: float
    """RMS reprojection error of `pose` (px)."""
    alternative: np.ndarray | None
    """The other solution of the planar ambiguity if it is plausible (see `ambiguity_px`)."""
    alternative_error_px: float
    decision_margin: float


class SafeDetector(pupil_apriltags.Detector):
    """pupil_apriltags.Detector, freed in the order the C library needs.

    pupil-apriltags 1.0.4 frees the tag families before the detector, whose destructor then
    reads them: an intermittent segfault when a detector is deleted (every time with glibc's
    MALLOC_PERTURB_ set). Here the detector goes first, then its families.
    """

    def __del__(self) -> None:
        detector = getattr(self, "tag_detector_ptr", None)
        if detector is None:
            return
        self.tag_detector_ptr = None
        self.libc.apriltag_detector_destroy.restype = None
        self.libc.apriltag_detector_destroy(detector)
        for family, pointer in self.tag_families.items():
            destroy = getattr(self.libc, f"{family}_destroy")
            destroy.restype = None
            destroy(pointer)
        self.tag_families = {}


class TagDetector:
    """Finds the configured tags in a grey image and estimates their poses."""

    def __init__(self, config: DetectorConfig):
        if config.tag_size <= 0.0:
            raise ValueError(f"tag_size must be positive, got {config.tag_size}")
        if "," in config.family or " " in config.family.strip():
            raise ValueError(f"one tag family only, got {config.family!r}")
        if config.family not in FAMILIES:
            raise ValueError(f"unknown tag family {config.family!r}; use one of "
                             f"{', '.join(FAMILIES)}")
        self.config = config
        self._detector = SafeDetector(
            families=config.family, nthreads=config.nthreads,
            quad_decimate=config.quad_decimate, quad_sigma=config.quad_sigma, refine_edges=1,
            decode_sharpening=config.decode_sharpening)
        h = config.tag_size / 2
        self._tag_corners = np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])

    def detect(self, gray: np.ndarray,
               camera_params: tuple[float, float, float, float]) -> list[TagObservation]:
        """Tracked tags in `gray` (uint8, H x W, undistorted), best decision margin first.

        `camera_params` are fx, fy, cx, cy (px) of that image.
        """
        if gray.dtype != np.uint8 or gray.ndim != 2:
            raise ValueError(f"need a uint8 grey image, got {gray.dtype} {gray.shape}")
        wanted = set(self.config.tag_ids)
        found = []
        for det in self._detector.detect(np.ascontiguousarray(gray)):
            if wanted and det.tag_id not in wanted:
                continue
            if det.decision_margin < self.config.min_decision_margin:
                continue
            # pupil-apriltags: corner 0 is (+x, +y) then (-x, +y), (-x, -y), (+x, -y), with
            # pixel centres at +0.5; reorder to this module's corner order and convention.
            corners = det.corners[[1, 0, 3, 2]].astype(np.float64) - 0.5
            if self.config.refine_corners:
                corners = refine_quad_corners(gray, corners)
            observation = self._solve(det.tag_id, corners, camera_params, det.decision_margin)
            if observation is not None:
                found.append(observation)
        return sorted(found, key=lambda o: -o.decision_margin)

    def _solve(self, tag_id: int, corners: np.ndarray,
               camera_params: tuple[float, float, float, float],
               margin: float) -> TagObservation | None:
        fx, fy, cx, cy = camera_params
        k = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
        count, rvecs, tvecs, errors = cv2.solvePnPGeneric(
            self._tag_corners, corners, k, None, flags=cv2.SOLVEPNP_IPPE_SQUARE)
        if count == 0:
            return None
        poses = [make_pose(cv2.Rodrigues(r)[0], t) for r, t in zip(rvecs, tvecs, strict=True)]
        errs = [float(e) for e in np.asarray(errors).reshape(-1)]
        order = np.argsort(errs)
        best = int(order[0])
        if poses[best][2, 3] <= 0.0:
            return None
        alternative, alt_err = None, float("inf")
        if count > 1:
            other = int(order[1])
            if errs[other] < self.config.ambiguity_px and poses[other][2, 3] > 0.0:
                alternative, alt_err = poses[other], errs[other]
        return TagObservation(tag_id=tag_id, corners=corners, pose=poses[best],
                              error_px=errs[best], alternative=alternative,
                              alternative_error_px=alt_err, decision_margin=float(margin))


def refine_quad_corners(gray: np.ndarray, corners: np.ndarray, search_px: float = 2.0,
                        step_px: float = 0.25) -> np.ndarray:
    """Corners (4, 2) of a dark quad on a light surround, re-intersected from edge line fits.

    Along each side the edge is located to sub-pixel precision as the centroid of the intensity
    gradient across it (within +-`search_px`), a line is fitted, and neighbouring lines are
    intersected. A side too short or flat to fit leaves the input corners unchanged.
    """
    quad = np.asarray(corners, dtype=np.float64)
    centre = quad.mean(axis=0)
    image = gray.astype(np.float32)
    offsets = np.arange(-search_px, search_px + 1e-9, step_px)
    mids = (offsets[:-1] + offsets[1:]) / 2
    lines = []
    for i in range(4):
        start, end = quad[i], quad[(i + 1) % 4]
        length = float(np.linalg.norm(end - start))
        if length < 8.0:
            return quad
        along = (end - start) / length
        normal = np.array([-along[1], along[0]])
        if np.dot(centre - start, normal) > 0.0:
            normal = -normal  # points outwards: dark inside to light outside
        samples = start + np.linspace(0.15, 0.85, int(length))[:, None] * (end - start)
        grid = (samples[:, None, :] + offsets[None, :, None] * normal).astype(np.float32)
        profiles = cv2.remap(image, grid[..., 0], grid[..., 1], cv2.INTER_LINEAR)
        rise = np.clip(np.diff(profiles, axis=1), 0.0, None)
        weight = rise.sum(axis=1)
        usable = weight > 1e-3
        if usable.sum() < 4:
            return quad
        shift = (rise[usable] * mids).sum(axis=1) / weight[usable]
        edge = samples[usable] + shift[:, None] * normal
        vx, vy, x0, y0 = cv2.fitLine(edge.astype(np.float32), cv2.DIST_L2, 0, 0.01, 0.01).ravel()
        lines.append((np.array([x0, y0], dtype=np.float64), np.array([vx, vy], dtype=np.float64)))
    refined = np.empty_like(quad)
    for i in range(4):
        (p1, v1), (p2, v2) = lines[i - 1], lines[i]
        system = np.column_stack([v1, -v2])
        if abs(np.linalg.det(system)) < 1e-6:
            return quad
        refined[i] = p1 + np.linalg.solve(system, p2 - p1)[0] * v1
    if np.max(np.linalg.norm(refined - quad, axis=1)) > search_px:
        return quad  # the fit wandered off (occlusion, clutter): keep the detector's corners
    return refined
