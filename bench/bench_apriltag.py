"""Throughput and latency of AprilTag detection + pose at 640x480 on one core.

    .venv/bin/python bench/bench_apriltag.py [--frames 120] [--repeats 3] [--node]

Frames are synthetic (apriltag_tracker.synthetic): a 4 cm tag36h11 at 0.3-0.6 m, random tilt
and roll, pixel noise, half of them over a cluttered background, rendered before timing.
Each configuration runs the full ObjectTracker.process (undistort if distorted, detect,
refine corners, IPPE pose, filter, palm angle) with one detector thread, the process pinned
to one CPU core. Prints one line per configuration: frames/s and per-frame latency.

With `--node` it also measures the tracker node over DDS (ROS_AUTOMATIC_DISCOVERY_RANGE
=LOCALHOST, ROS_DOMAIN_ID from the environment, default 90): the node pinned to the other core,
640x480 rgb8 frames published on /camera/image_raw at 30 Hz (best effort, as the sim and most
camera drivers publish, and reliable) and then as fast as the node keeps up, the latency from
publishing a frame to receiving its /object/pose.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from apriltag_tracker.detector import DetectorConfig
from apriltag_tracker.pipeline import ObjectTracker, PipelineConfig
from apriltag_tracker.synthetic import (
    clutter_background,
    look_at_pose,
    pinhole_calibration,
    render_tag,
)
from apriltag_tracker.transforms import rotation_angle_between

TAG_SIZE = 0.04

CONFIGS = {
    "default (dec 2, sigma 0.8, refine)": ({}, False),
    "raw corners (no refinement)": ({"refine_corners": False}, False),
    "quad_sigma 0 (no blur)": ({"quad_sigma": 0.0}, False),
    "quad_decimate 1": ({"quad_decimate": 1.0}, False),
    "default + undistortion": ({}, True),
}


def make_frames(count: int, distorted: bool, seed: int = 0):
    """(frames, truths) of a 640x480 camera; with `distorted`, raw frames of a barrel lens."""
    rng = np.random.default_rng(seed)
    distortion = [-0.25, 0.08, 0.0, 0.0, 0.0] if distorted else None
    camera = pinhole_calibration(640, 480, 600.0, distortion)
    frames, truths = [], []
    for i in range(count):
        distance = rng.uniform(0.3, 0.6)
        tilt = rng.uniform(-0.5, 0.5, 2)
        truth = look_at_pose(distance, tilt[0], tilt[1], rng.uniform(-np.pi, np.pi),
                             tuple(rng.uniform(-0.15, 0.15, 2) * distance))
        background = clutter_background(640, 480, rng) if i % 2 else 128
        frames.append(render_tag(camera, truth, 0, TAG_SIZE, background, noise_std=2.0,
                                 rng=rng))
        truths.append(truth)
    return camera, frames, truths


def run(name: str, overrides: dict, distorted: bool, frames_count: int, repeats: int) -> None:
    camera, frames, truths = make_frames(frames_count, distorted)
    config = PipelineConfig(detector=DetectorConfig(tag_ids=[0], tag_size=TAG_SIZE, nthreads=1,
                                                    **overrides))
    tracker = ObjectTracker(config, camera)
    tracker.process(frames[0], 0.0)  # warm-up
    latencies, position_errors, rotation_errors, seen = [], [], [], 0
    started = time.perf_counter()
    for _ in range(repeats):
        for frame, truth in zip(frames, truths, strict=True):
            tracker.pose_filter.reset()  # independent poses, not a track
            t0 = time.perf_counter()
            result = tracker.process(frame, 0.0)
            latencies.append(time.perf_counter() - t0)
            if result.visible:
                seen += 1
                position_errors.append(np.linalg.norm(result.pose[:3, 3] - truth[:3, 3]))
                rotation_errors.append(rotation_angle_between(result.pose[:3, :3],
                                                              truth[:3, :3]))
    elapsed = time.perf_counter() - started
    total = repeats * len(frames)
    ms = 1e3 * np.asarray(latencies)
    print(f"{name:36s} {total / elapsed:7.1f} frames/s  latency ms mean {ms.mean():5.2f} "
          f"p50 {np.percentile(ms, 50):5.2f} p95 {np.percentile(ms, 95):5.2f} "
          f"max {ms.max():5.2f}  seen {seen / total:.3f}  "
          f"pos err mean/max {1e3 * np.mean(position_errors):.2f}/"
          f"{1e3 * np.max(position_errors):.2f} mm  "
          f"rot err mean/max {np.degrees(np.mean(rotation_errors)):.2f}/"
          f"{np.degrees(np.max(rotation_errors)):.2f} deg")


def node_latency(frames: list[np.ndarray], camera, rate: float, reliable: bool, seconds: float,
                 core: int) -> None:
    """Publish `frames` (grey) as rgb8 at `rate` Hz (0: each after the previous pose) for
    `seconds`, best effort like the sim or `reliable` at both ends; print publish-to-pose
    latency and the share of frames that got a pose."""
    from geometry_msgs.msg import PoseStamped
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import CameraInfo, Image

    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # for tests.ros_helpers
    from tests.ros_helpers import NodeProcess, RosProbe, wait_until

    domain = int(os.environ.get("ROS_DOMAIN_ID", "90"))
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    params = {"tag_ids": [0], "tag_size": TAG_SIZE, "publish_annotated": False,
              "image_reliable": reliable}
    info = CameraInfo(width=camera.width, height=camera.height, distortion_model="plumb_bob",
                      k=camera.camera_matrix.reshape(-1).tolist(), d=[0.0] * 5,
                      p=camera.projection.reshape(-1).tolist())
    messages = []
    for frame in frames:
        rgb = cv2.cvtColor(frame, cv2.COLOR_GRAY2RGB)
        messages.append(Image(height=camera.height, width=camera.width, encoding="rgb8",
                              step=3 * camera.width, data=rgb.tobytes()))
    with NodeProcess("apriltag_tracker.tracker", domain, params) as node, \
            RosProbe(domain) as probe:
        os.sched_setaffinity(node.proc.pid, {core})
        arrived: dict[int, float] = {}
        probe.node.create_subscription(
            PoseStamped, "/object/pose",
            lambda m: arrived.setdefault(m.header.stamp.sec // 2, time.perf_counter()), 100)
        infos = probe.publisher("/camera/camera_info", CameraInfo)
        images = probe.publisher("/camera/image_raw", Image,
                                 2 if reliable else qos_profile_sensor_data)
        infos.publish(info)
        sent: dict[int, float] = {}
        index = 0
        deadline = time.perf_counter() + seconds
        next_due = time.perf_counter()
        while time.perf_counter() < deadline:
            msg = messages[index % len(messages)]
            index += 1
            msg.header.stamp.sec = 2 * index  # 2 s apart: each pose starts a new track
            infos.publish(info)
            sent[index] = time.perf_counter()
            images.publish(msg)
            if rate > 0:
                next_due += 1.0 / rate
                time.sleep(max(0.0, next_due - time.perf_counter()))
            else:  # closed loop: the next frame once this one's pose is back (or 0.5 s)
                with contextlib.suppress(TimeoutError):
                    wait_until(lambda i=index: i in arrived, 0.5, 0.0005)
        time.sleep(0.5)  # the last poses in flight
    got = [arrived[i] - sent[i] for i in sent if i in arrived]
    ms = 1e3 * np.asarray(got)
    label = (f"{rate:.0f} Hz" if rate > 0 else "closed loop") + (
        ", reliable" if reliable else ", best effort")
    print(f"node over DDS, {label:24s} {len(sent) / seconds:6.1f} frames/s sent, "
          f"{len(got) / len(sent):.3f} with a pose; publish-to-pose ms mean {ms.mean():5.2f} "
          f"p50 {np.percentile(ms, 50):5.2f} p95 {np.percentile(ms, 95):5.2f} "
          f"max {ms.max():5.2f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=120, help="distinct frames per config")
    parser.add_argument("--repeats", type=int, default=3, help="passes over the frames")
    parser.add_argument("--core", type=int, default=0, help="CPU core to pin to")
    parser.add_argument("--node", action="store_true", help="also measure the node over DDS")
    parser.add_argument("--seconds", type=float, default=10.0, help="per node measurement")
    args = parser.parse_args()
    os.sched_setaffinity(0, {args.core})
    cv2.setNumThreads(1)
    print(f"640x480, tag 4 cm at 0.3-0.6 m, {args.frames} frames x {args.repeats}, "
          f"pinned to core {args.core}, OpenCV {cv2.__version__}")
    for name, (overrides, distorted) in CONFIGS.items():
        run(name, overrides, distorted, args.frames, args.repeats)
    if args.node:
        camera, frames, _ = make_frames(min(args.frames, 60), distorted=False)
        node_core = (args.core + 1) % os.cpu_count()
        for rate, reliable in ((30.0, False), (30.0, True), (0.0, True)):
            node_latency(frames, camera, rate, reliable, args.seconds, node_core)


if __name__ == "__main__":
    main()
