"""The rendered camera of a `HandSim` as `/camera/image_raw` + `/camera/camera_info` (sensor
QoS, rgb8, pinhole intrinsics without distortion), what a USB camera driver gives the tracker;
shared by the sim node and the hardware twin."""

from __future__ import annotations

from array import array

import numpy as np
from builtin_interfaces.msg import Time
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, Image

from mopac_ros.sim.hand_sim import HandSim
from ros_support import topics


class CameraPublisher:
    """Publishes frames of `width` x `height` px rendered by `sim` (`publish`)."""

    def __init__(self, node: Node, sim: HandSim, width: int, height: int, frame_id: str) -> None:
        self.width, self.height, self.frame_id = width, height, frame_id
        self.image_pub = node.create_publisher(Image, topics.CAMERA_IMAGE, topics.SENSOR_QOS)
        self.info_pub = node.create_publisher(CameraInfo, topics.CAMERA_INFO, topics.SENSOR_QOS)
        fx, fy, cx, cy = sim.camera_intrinsics(width, height)
        self.info = CameraInfo(height=height, width=width, distortion_model="plumb_bob",
                               d=[0.0] * 5, k=[fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0],
                               r=[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
                               p=[fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0])

    def publish(self, frame: np.ndarray, stamp: Time) -> None:
        """One frame (uint8, shape (height, width, 3)) and its camera_info, stamped `stamp`."""
        # array('B'): the message takes it as is; bytes would be checked value by value in
        # Python (~0.1 s a 640x480 frame, holding the GIL)
        image = Image(height=self.height, width=self.width, encoding="rgb8", is_bigendian=0,
                      step=3 * self.width, data=array("B", frame.tobytes()))
        image.header.stamp, image.header.frame_id = stamp, self.frame_id
        self.info.header = image.header
        self.image_pub.publish(image)
        self.info_pub.publish(self.info)
