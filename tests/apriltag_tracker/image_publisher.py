"""A camera stand-in process for the transport test: `python image_publisher.py COUNT RATE`.

Publishes COUNT 640x480 rgb8 frames of tag 4 (stamps 1..COUNT s) on /camera/image_raw best
effort, like the sim node, at RATE Hz once a subscriber has matched, each with its camera_info,
then exits. Runs in its own process so that it takes the environment's Fast DDS profile.
"""

import sys
import time

import cv2
import rclpy
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import CameraInfo, Image

from apriltag_tracker.image_codec import image_fields
from apriltag_tracker.synthetic import look_at_pose, pinhole_calibration, render_tag


def main() -> None:
    count, rate = int(sys.argv[1]), float(sys.argv[2])
    camera = pinhole_calibration(640, 480, 600.0)
    frame = cv2.cvtColor(render_tag(camera, look_at_pose(0.45, 0.3), 4, 0.04), cv2.COLOR_GRAY2RGB)
    rclpy.init()
    node = rclpy.create_node("image_publisher")
    images = node.create_publisher(Image, "/camera/image_raw", qos_profile_sensor_data)
    infos = node.create_publisher(CameraInfo, "/camera/camera_info", qos_profile_sensor_data)
    deadline = time.monotonic() + 60.0
    while images.get_subscription_count() == 0 and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(1.0)  # discovery of the subscriber's locators settles after the match
    info = CameraInfo(width=640, height=480, distortion_model="plumb_bob", d=[0.0] * 5,
                      k=camera.camera_matrix.reshape(-1).tolist(),
                      p=camera.projection.reshape(-1).tolist())
    image = Image()
    image.encoding, image.height, image.width, image.step, image.data = image_fields(frame)
    image.encoding = "rgb8"
    start = time.monotonic()
    for index in range(count):
        image.header.stamp.sec = info.header.stamp.sec = index + 1
        infos.publish(info)
        images.publish(image)
        time.sleep(max(0.0, start + (index + 1) / rate - time.monotonic()))
    time.sleep(1.0)  # let the last samples leave before the participant goes
    node.destroy_node()
    rclpy.shutdown()


if __name__ == "__main__":
    main()
