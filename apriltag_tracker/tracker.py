"""The apriltag_tracker node: camera frames in, the tagged object's pose out.

Input: its own camera source (parameter `source`: device, video file or image folder, with
`calibration_file`), or, with `source` empty, `/camera/image_raw` + `/camera/camera_info`.
Output: `/object/pose` (geometry_msgs/PoseStamped, only when seen), `/object/visible`
(std_msgs/Bool, every frame), `/apriltag/image_annotated` (sensor_msgs/Image, optional) and
`/diagnostics`. A camera that fails is reported, closed and reopened every `retry_interval` s.

    python -m apriltag_tracker.tracker --ros-args --params-file apriltag_tracker/config/tracker.yaml
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import Bool

from apriltag_tracker.annotate import annotate
from apriltag_tracker.calibration import CalibrationError, CameraCalibration, load_calibration
from apriltag_tracker.camera_source import (
    SYNTHETIC,
    CameraError,
    CameraSource,
    SourceConfig,
    StreamEnded,
    SyntheticSource,
    open_source,
)
from apriltag_tracker.detector import DetectorConfig
from apriltag_tracker.image_codec import image_array, image_fields, to_gray
from apriltag_tracker.pipeline import ObjectTracker, PipelineConfig
from apriltag_tracker.pose_filter import PoseFilterConfig
from apriltag_tracker.tracker_stats import TrackerStats
from apriltag_tracker.transforms import pose_from_vector, pose_to_vector
from ros_support import topics
from ros_support.node import SafeNode, declare_config, run


@dataclass
class TrackerConfig:
    """The tracker node's own parameters (besides SourceConfig, DetectorConfig and
    PoseFilterConfig, whose fields are parameters too)."""

    calibration_file: str = ""
    """camera_info YAML (intrinsics, optional camera_in_palm); needed with a camera `source`,
    optional with the topics (camera_info wins)"""
    camera_in_palm: list[float] = field(default_factory=list)
    """pose of the camera optical frame in the palm frame: x y z qx qy qz qw (m); overrides the
    calibration file's"""
    tag_in_object: list[float] = field(default_factory=list)
    """pose of each tag in the object frame, 7 numbers (x y z qx qy qz qw) per id of tag_ids, in
    that order"""
    undistort: bool = True
    """undistort frames before detection"""
    palm_axis: list[float] = field(default_factory=lambda: [0.0, 0.0, 1.0])
    """axis of the palm angle, in the output frame"""
    angle_reference: list[float] = field(default_factory=lambda: [1.0, 0.0, 0.0])
    """object direction whose turn is the palm angle"""
    image_reliable: bool = False
    """subscribe to /camera/image_raw reliable (the publisher must be reliable too) instead of
    best effort; see docs/calibration.md"""
    publish_annotated: bool = True
    """publish /apriltag/image_annotated"""
    camera_frame_id: str = "camera_optical_frame"
    """frame of poses without camera_in_palm (own source; with topics the image's frame_id is
    used)"""
    palm_frame_id: str = "palm"
    """frame of poses when camera_in_palm is known"""
    frame_timeout: float = 2.0
    """no frame for this long (s) is reported as a camera fault"""
    retry_interval: float = 1.0
    """seconds between attempts to reopen a failed camera"""
    diagnostics_period: float = 1.0
    """seconds between /diagnostics messages"""


class TrackerNode(SafeNode):
    """Publishes the object pose from each camera frame; the work is in ObjectTracker."""

    def __init__(self) -> None:
        super().__init__("apriltag_tracker")
        self.cfg = cfg = declare_config(self, TrackerConfig)
        self.source_config = declare_config(self, SourceConfig, defaults=SourceConfig(source=""))
        detector = declare_config(self, DetectorConfig)
        self.pipeline_config = PipelineConfig(
            detector=detector, pose_filter=declare_config(self, PoseFilterConfig),
            tag_in_object=_tag_poses(cfg.tag_in_object, detector.tag_ids),
            undistort=cfg.undistort, palm_axis=cfg.palm_axis,
            angle_reference=cfg.angle_reference)
        self.own_source = bool(self.source_config.source)
        self.file_calibration = self._file_calibration()
        self.tracker: ObjectTracker | None = None
        if self.file_calibration is not None:
            self.tracker = ObjectTracker(self.pipeline_config, self.file_calibration)
        elif self.own_source:
            raise CalibrationError("an own camera source needs `calibration_file`")
        self.stats = TrackerStats(cfg.frame_timeout)
        self._lock = threading.Lock()

        self.pose_pub = self.create_publisher(PoseStamped, topics.OBJECT_POSE, topics.EVENT_QOS)
        self.visible_pub = self.create_publisher(Bool, topics.OBJECT_VISIBLE, topics.EVENT_QOS)
        self.annotated_pub = (self.create_publisher(Image, topics.ANNOTATED_IMAGE,
                                                    topics.DEBUG_IMAGE_QOS)
                              if cfg.publish_annotated else None)
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS,
                                                     topics.EVENT_QOS)
        self.create_timer(cfg.diagnostics_period, self.publish_diagnostics)
        self._stop = threading.Event()
        self._capture_thread: threading.Thread | None = None
        if self.own_source:
            self._capture_thread = threading.Thread(target=self._capture_loop, daemon=True)
            self._capture_thread.start()
        else:
            image_qos = topics.RELIABLE_IMAGE_QOS if cfg.image_reliable else topics.SENSOR_QOS
            self.create_subscription(Image, topics.CAMERA_IMAGE, self.on_image, image_qos)
            self.create_subscription(CameraInfo, topics.CAMERA_INFO, self.on_camera_info,
                                     topics.SENSOR_QOS)
        self.get_logger().info(
            f"tracking {self.pipeline_config.detector.family} ids "
            f"{self.pipeline_config.detector.tag_ids} from "
            f"{self.source_config.source if self.own_source else topics.CAMERA_IMAGE}")

    # ---- parameters -------------------------------------------------------------------
    def _file_calibration(self) -> CameraCalibration | None:
        path = self.cfg.calibration_file
        calibration = load_calibration(path) if path else None
        if calibration is None and self.source_config.source == SYNTHETIC:
            calibration = SyntheticSource.calibration_for(self.source_config)
        if self.cfg.camera_in_palm and calibration is not None:
            calibration.camera_in_palm = pose_from_vector(self.cfg.camera_in_palm)
        return calibration

    def _camera_in_palm(self) -> np.ndarray | None:
        if self.cfg.camera_in_palm:
            return pose_from_vector(self.cfg.camera_in_palm)
        return None if self.file_calibration is None else self.file_calibration.camera_in_palm

    # ---- inputs -----------------------------------------------------------------------
    def on_camera_info(self, msg: CameraInfo) -> None:
        """Take intrinsics from camera_info (once, and again whenever they change)."""
        try:
            calibration = CameraCalibration.from_camera_info(
                msg.width, msg.height, list(msg.k), list(msg.d), list(msg.r), list(msg.p),
                msg.distortion_model, self._camera_in_palm())
        except CalibrationError as err:
            self.stats.error(f"bad camera_info: {err}")
            return
        with self._lock:
            current = self.tracker.calibration if self.tracker is not None else None
            if current is not None and _same_intrinsics(current, calibration):
                return
            if self.tracker is None:
                self.tracker = ObjectTracker(self.pipeline_config, calibration)
            else:
                self.tracker.set_calibration(calibration)
        self.get_logger().info(f"camera_info {msg.width}x{msg.height} fx {msg.k[0]:.1f}")

    def on_image(self, msg: Image) -> None:
        """Track one image from /camera/image_raw; a malformed one is logged and dropped."""
        received = time.time()
        try:
            pixels = image_array(msg.encoding, msg.height, msg.width, msg.step, msg.data)
            gray = to_gray(pixels, msg.encoding)
        except ValueError as err:
            self.stats.error(f"dropped image: {err}")
            self.get_logger().warning(f"dropped image: {err}", throttle_duration_sec=5.0)
            return
        stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        frame_id = msg.header.frame_id or self.cfg.camera_frame_id
        self._track(gray, stamp if stamp > 0 else received, msg.header.stamp, frame_id,
                    received)

    def _capture_loop(self) -> None:
        """Own source: read frames, reopening the camera after any failure."""
        source: CameraSource | None = None
        retry = self.cfg.retry_interval
        while not self._stop.is_set():
            if source is None:
                try:
                    source = open_source(self.source_config)
                    self.stats.camera_opened(source.description)
                    self.get_logger().info(f"opened {source.description}")
                except CameraError as err:
                    self.stats.error(str(err))
                    self.get_logger().warning(str(err), throttle_duration_sec=10.0)
                    self._stop.wait(retry)
                    continue
            try:
                frame = source.read()
            except StreamEnded as err:
                self.stats.error(str(err))
                self.get_logger().info(f"{err}; no more frames")
                break
            except CameraError as err:
                self.stats.error(str(err))
                self.get_logger().warning(f"{err}; reopening", throttle_duration_sec=10.0)
                source.close()
                source = None
                self._stop.wait(retry)
                continue
            image = frame.image
            gray = image if image.ndim == 2 else to_gray(image, "bgr8")
            seconds = int(frame.stamp)
            stamp_msg = Time(sec=seconds, nanosec=int((frame.stamp - seconds) * 1e9))
            self._track(gray, frame.stamp, stamp_msg, self.cfg.camera_frame_id, frame.stamp)
        if source is not None:
            source.close()

    # ---- tracking and outputs -------------------------------------------------------------
    def _track(self, gray: np.ndarray, stamp: float, stamp_msg: Time, frame_id: str,
               arrived: float) -> None:
        """Track one frame taken at `stamp` (s, the header's clock) that arrived at `arrived`
        (wall clock s); publish its pose, visibility and debug image."""
        with self._lock:
            tracker = self.tracker
        if tracker is None:
            self.stats.error("no calibration yet (waiting for /camera/camera_info)")
            self.visible_pub.publish(Bool(data=False))
            return
        started = time.time()
        try:
            result = tracker.process(gray, stamp)
        except (ValueError, CalibrationError) as err:
            self.stats.error(f"dropped frame: {err}")
            self.get_logger().warning(f"dropped frame: {err}", throttle_duration_sec=5.0)
            return
        if result.visible:
            msg = PoseStamped()
            msg.header.stamp = stamp_msg
            msg.header.frame_id = self.cfg.palm_frame_id if tracker.output_in_palm else frame_id
            x, y, z, qx, qy, qz, qw = (float(v) for v in pose_to_vector(result.pose))
            msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = x, y, z
            o = msg.pose.orientation
            o.x, o.y, o.z, o.w = qx, qy, qz, qw
            self.pose_pub.publish(msg)
        self.visible_pub.publish(Bool(data=result.visible))
        if self.annotated_pub is not None and self.annotated_pub.get_subscription_count() > 0:
            canvas = annotate(result.image, result.observations, tracker.camera_params,
                              self.pipeline_config.detector.tag_size, result.visible)
            image_msg = Image()
            image_msg.header.stamp, image_msg.header.frame_id = stamp_msg, frame_id
            (image_msg.encoding, image_msg.height, image_msg.width, image_msg.step,
             image_msg.data) = image_fields(canvas)
            self.annotated_pub.publish(image_msg)
        done = time.time()
        self.stats.frame(result.visible, result.status, processing=done - started,
                         latency=done - arrived, palm_angle=result.palm_angle,
                         filter_counts=(tracker.pose_filter.rejected_total,
                                        tracker.pose_filter.flips_corrected))

    def publish_diagnostics(self) -> None:
        """Frame rate, detection rate, latency and camera health on /diagnostics."""
        report = self.stats.report()
        status = DiagnosticStatus(level=report.level, name="apriltag_tracker: camera",
                                  message=report.message,
                                  hardware_id=self.source_config.source or topics.CAMERA_IMAGE)
        status.values = [KeyValue(key=k, value=v) for k, v in report.values.items()]
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self.diagnostics_pub.publish(array)

    def make_safe(self) -> None:
        """End the capture thread and release the camera."""
        self._stop.set()
        if self._capture_thread is not None:
            self._capture_thread.join(5.0)


def _same_intrinsics(a: CameraCalibration, b: CameraCalibration) -> bool:
    return ((a.width, a.height) == (b.width, b.height)
            and np.allclose(a.camera_matrix, b.camera_matrix)
            and np.array_equal(a.distortion, b.distortion)
            and np.allclose(a.projection, b.projection))


def _tag_poses(values: list[float], ids: list[int]) -> dict[int, np.ndarray]:
    """T_object_tag per tag id from `tag_in_object` (7 numbers per id of `ids`; [] = none)."""
    if not values:
        return {}
    if len(values) != 7 * len(ids):
        raise ValueError(f"tag_in_object needs 7 numbers per tag id ({len(ids)} ids), "
                         f"got {len(values)}")
    return {tag_id: pose_from_vector(values[7 * i: 7 * i + 7]) for i, tag_id in enumerate(ids)}


def main(args: list[str] | None = None) -> None:
    run("apriltag_tracker", TrackerNode, args)


if __name__ == "__main__":
    main()
