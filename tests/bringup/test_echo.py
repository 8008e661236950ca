"""`python -m bringup echo/list` against publishers of an in-test node over real DDS."""

from __future__ import annotations

import subprocess
import sys

import pytest
import yaml
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, String

from bringup import echo
from tests.ros_helpers import RosProbe, ros_env

LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)


def run(domain: int, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "bringup", *args], env=ros_env(domain),
                          capture_output=True, text=True, timeout=120)


def documents(stdout: str) -> list:
    assert stdout.endswith("---\n"), stdout
    return [yaml.safe_load(d) for d in stdout.split("---\n")[:-1]]


@pytest.fixture
def probe(ros_domain_id):
    with RosProbe(ros_domain_id, "echo_test_publisher") as p:
        yield p


def publish_every(probe: RosProbe, topic: str, msg_type: type, msg, qos=10, period=0.05):
    pub = probe.node.create_publisher(msg_type, topic, qos)
    probe.node.create_timer(period, lambda: pub.publish(msg))
    return pub


def test_echo_string_with_type_from_the_graph(probe, ros_domain_id):
    publish_every(probe, "/bringup_test/chatter", String, String(data="hello: world"))
    result = run(ros_domain_id, "echo", "bringup_test/chatter", "--count", "3", "--timeout", "60")
    assert result.returncode == 0, result.stderr
    assert documents(result.stdout) == [{"data": "hello: world"}] * 3


def test_echo_best_effort_joint_states(probe, ros_domain_id):
    msg = JointState(name=["twist", "pair", "finger", "thumb"], position=[0.1, 0.2, -0.3, 1.5],
                     velocity=[0.0, 1.0, 2.0, 3.0], effort=[])
    msg.header.frame_id = "palm"
    publish_every(probe, "/hand/joint_states", JointState, msg, qos_profile_sensor_data)
    result = run(ros_domain_id, "echo", "/hand/joint_states", "--once", "--timeout", "60")
    assert result.returncode == 0, result.stderr
    [doc] = documents(result.stdout)
    assert doc["name"] == ["twist", "pair", "finger", "thumb"]
    assert doc["position"] == [0.1, 0.2, -0.3, 1.5]
    assert doc["effort"] == [] and doc["header"]["frame_id"] == "palm"
    assert set(doc["header"]["stamp"]) == {"sec", "nanosec"}
    if echo.ros_message_to_yaml is None:  # our own formatter: numbers inline
        assert "position: [0.1, 0.2, -0.3, 1.5]\n" in result.stdout


def test_echo_latched_bool_published_before_echo_starts(probe, ros_domain_id):
    pub = probe.node.create_publisher(Bool, "/estop", LATCHED)
    pub.publish(Bool(data=True))  # once, before the echo exists
    result = run(ros_domain_id, "echo", "/estop", "--once", "--type", "std_msgs/Bool",
                 "--timeout", "60")
    assert result.returncode == 0, result.stderr
    assert documents(result.stdout) == [{"data": True}]


def test_echo_gives_up_without_a_publisher(ros_domain_id):
    result = run(ros_domain_id, "echo", "/nobody", "--timeout", "0.5")
    assert result.returncode == 1
    assert "no publisher of /nobody" in result.stderr


def test_list_shows_topics_and_types(probe, ros_domain_id):
    publish_every(probe, "/bringup_test/chatter", String, String(data="x"))
    publish_every(probe, "/hand/joint_states", JointState, JointState(), qos_profile_sensor_data)
    result = run(ros_domain_id, "list", "--spin-time", "3")
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    assert "/bringup_test/chatter [std_msgs/msg/String]" in lines
    assert "/hand/joint_states [sensor_msgs/msg/JointState]" in lines
    assert lines == sorted(lines)
