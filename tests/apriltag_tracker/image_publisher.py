"""A camera stand-in process for the transport test: `python image_publisher.py COUNT RATE`.

Publishes COUNT 640x480 rgb8 frames of tag 4 (stamps 1..COUNT s) on /camera/image_raw best
effort, like the sim node, at RATE Hz, each with its camera_info, then exits. It starts once the
path to the tracker carries whole frames (the tracker answered a blank frame on /object/visible)
and ends once the tracker's pose of the last frame is back (or 10 s after it was sent). Runs in
its own process so that it takes the environment's Fast DDS profile.
"""

import sys
import time
from collections.abc import Callable

import cv2
import numpy as np
import rclpy
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import Bool

from apriltag_tracker.image_codec import image_fields
from apriltag_tracker.synthetic import look_at_pose, pinhole_calibration, render_tag

START_TIMEOUT = 60.0  # s for the tracker to answer a blank frame
END_TIMEOUT = 10.0  # s for the pose of the last frame


def rgb8(pixels: np.ndarray) -> Image:
    """An rgb8 Image of `pixels` [480, 640, 3] uint8."""
    image = Image()
    image.encoding, image.height, image.width, image.step, image.data = image_fields(pixels)
    image.encoding = "rgb8"
    return image


def spin_until(node: Node, done: Callable[[], bool], deadline: float,
               between: Callable[[], None] = lambda: None) -> bool:
    """Serve `node`'s callbacks until `done()` or the monotonic `deadline`; `between()` after each
    wait of at most 0.2 s. Returns `done()`."""
    while not done() and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=min(0.2, max(0.0, deadline - time.monotonic())))
        between()
    return done()


def main() -> None:
    count, rate = int(sys.argv[1]), float(sys.argv[2])
    camera = pinhole_calibration(640, 480, 600.0)
    frame = cv2.cvtColor(render_tag(camera, look_at_pose(0.45, 0.3), 4, 0.04), cv2.COLOR_GRAY2RGB)
    rclpy.init()
    node = rclpy.create_node("image_publisher")
    images = node.create_publisher(Image, "/camera/image_raw", qos_profile_sensor_data)
    infos = node.create_publisher(CameraInfo, "/camera/camera_info", qos_profile_sensor_data)
    answered: list[Bool] = []
    pose_stamps: list[int] = []
    node.create_subscription(Bool, "/object/visible", answered.append, 10)
    node.create_subscription(PoseStamped, "/object/pose",
                             lambda msg: pose_stamps.append(msg.header.stamp.sec), 10)
    info = CameraInfo(width=640, height=480, distortion_model="plumb_bob", d=[0.0] * 5,
                      k=camera.camera_matrix.reshape(-1).tolist(),
                      p=camera.projection.reshape(-1).tolist())
    blank = rgb8(np.zeros_like(frame))  # stamp 0, no tag: answered on /object/visible only

    def send_blank() -> None:
        infos.publish(info)
        images.publish(blank)

    if not spin_until(node, lambda: bool(answered), time.monotonic() + START_TIMEOUT,
                      send_blank):
        sys.exit(f"the tracker answered no frame within {START_TIMEOUT:g} s")
    image = rgb8(frame)
    start = time.monotonic()
    for index in range(count):
        image.header.stamp.sec = info.header.stamp.sec = index + 1
        infos.publish(info)
        images.publish(image)
        spin_until(node, lambda: False, start + (index + 1) / rate)  # pace to RATE
    # the last frame may have been lost: then the deadline ends the wait
    spin_until(node, lambda: count in pose_stamps, time.monotonic() + END_TIMEOUT)
    node.destroy_node()
    rclpy.shutdown()


if __name__ == "__main__":
    main()
