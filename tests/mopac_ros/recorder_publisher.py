"""A publisher process for recorder tests and benchmarks: `count` messages on each of four topics
with different types and QoS, at `rate` Hz, once the recorder's subscriptions have matched.

    python tests/mopac_ros/recorder_publisher.py --ros-args -p count:=50 -p rate:=100.0

Topics: /test/joint_states (JointState, sensor QoS), /test/transition (Float64MultiArray with
transition segments, reliable depth 100 like the env node's), /test/image (Image
`width`x`height` rgb8, sensor QoS; with `best_effort:=false` both are reliable depth 100),
/test/latched (String, reliable transient_local, one message). It stays alive after publishing
(so a late subscriber still sees the latched message) until SIGINT.
"""

from __future__ import annotations

import time

import numpy as np
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import Image, JointState
from std_msgs.msg import String

from mopac_ros import segments


def transition(i: int):
    """A /mopac/transition-shaped message numbered `i`."""
    values = {"obs": np.full(6, float(i)), "action": np.full(4, 0.1), "reward": float(i),
              "next_obs": np.full(6, i + 1.0), "step": float(i), "valid": 1.0}
    return segments.to_msg(segments.pack({k: values.get(k, 0.0) for k in segments.TRANSITION}))


def main() -> None:
    rclpy.init()
    node = rclpy.create_node("recorder_test_publisher")
    count = node.declare_parameter("count", 50).value
    rate = node.declare_parameter("rate", 100.0).value
    width = node.declare_parameter("width", 320).value
    height = node.declare_parameter("height", 240).value
    image_every = node.declare_parameter("image_every", 1).value
    reliable = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    sensor = (qos_profile_sensor_data if node.declare_parameter("best_effort", True).value
              else reliable)
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    pubs = {
        "joint": node.create_publisher(JointState, "/test/joint_states", sensor),
        "transition": node.create_publisher(type(transition(0)), "/test/transition", reliable),
        "image": node.create_publisher(Image, "/test/image", sensor),
    }
    node.create_publisher(String, "/test/latched", latched).publish(String(data="latched"))
    try:
        while not all(p.get_subscription_count() for p in pubs.values()):
            rclpy.spin_once(node, timeout_sec=0.05)
        node.get_logger().info("subscribers matched; publishing")
        pixels = np.random.default_rng(0).integers(0, 255, width * height * 3, dtype=np.uint8)
        start = time.monotonic()
        images = 0
        for i in range(count):
            stamp = node.get_clock().now().to_msg()
            js = JointState(name=["twist", "pair", "finger", "thumb"],
                            position=[0.01 * i] * 4, velocity=[0.0] * 4, effort=[0.0] * 4)
            js.header.stamp = stamp
            pubs["joint"].publish(js)
            pubs["transition"].publish(transition(i))
            if i % image_every == 0:
                image = Image(height=height, width=width, encoding="rgb8", step=width * 3,
                              data=pixels.tobytes())
                image.header.stamp = stamp
                pubs["image"].publish(image)
                images += 1
            delay = start + (i + 1) / rate - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        node.get_logger().info(f"published {count} joint states, {count} transitions, "
                               f"{images} images in {time.monotonic() - start:.2f} s")
        while rclpy.ok():
            rclpy.spin_once(node, timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
