"""Our message-to-YAML conversion (used where rosidl_runtime_py is not installed) and the
QoS echo picks for a topic's publishers."""

from __future__ import annotations

import math
import re
from types import SimpleNamespace

import pytest
import yaml
from rclpy.qos import (
    DurabilityPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_sensor_data,
)
from sensor_msgs.msg import Image, JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, String

from bringup.echo import compatible_qos, message_class
from bringup.message_yaml import message_to_yaml, to_data


def test_joint_state_fields_in_order_with_inline_numbers():
    msg = JointState(name=["twist", "pair"], position=[0.1, -2.5], velocity=[], effort=[1.0, 2.0])
    msg.header.stamp.sec, msg.header.frame_id = 12, "palm"
    text = message_to_yaml(msg)
    assert text == ("header:\n  stamp:\n    sec: 12\n    nanosec: 0\n  frame_id: palm\n"
                    "name:\n- twist\n- pair\nposition: [0.1, -2.5]\nvelocity: []\n"
                    "effort: [1.0, 2.0]\n")


def test_strings_are_quoted_when_yaml_needs_it():
    for data in ("hello: world", "true", "- x", "", "3"):
        assert yaml.safe_load(message_to_yaml(String(data=data))) == {"data": data}


def test_nested_sequences_of_messages_and_special_floats():
    msg = Float64MultiArray(data=[math.nan, math.inf, 1e-9])
    msg.layout.dim.append(MultiArrayDimension(label="obs", size=3, stride=3))
    doc = yaml.safe_load(message_to_yaml(msg))
    assert doc["layout"] == {"dim": [{"label": "obs", "size": 3, "stride": 3}], "data_offset": 0}
    assert math.isnan(doc["data"][0]) and doc["data"][1:] == [math.inf, 1e-9]


def test_long_arrays_and_strings_are_cut_unless_asked_not_to():
    img = Image(height=1, width=300, encoding="mono8", data=list(range(256)) * 2)
    data = to_data(img, truncate_length=4)
    assert data["data"] == [0, 1, 2, 3, "..."] and data["encoding"] == "mono..."
    assert "data: [0, 1, 2, 3, '...']" in message_to_yaml(img, truncate_length=4)
    assert len(to_data(img, truncate_length=None)["data"]) == 512


def endpoint(qos: QoSProfile) -> SimpleNamespace:
    return SimpleNamespace(qos_profile=qos)


def test_qos_matches_every_publisher():
    reliable = QoSProfile(depth=10)
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    q = compatible_qos([endpoint(qos_profile_sensor_data)])
    assert (q.reliability, q.durability) == (ReliabilityPolicy.BEST_EFFORT,
                                             DurabilityPolicy.VOLATILE)
    q = compatible_qos([endpoint(latched)])
    assert (q.reliability, q.durability) == (ReliabilityPolicy.RELIABLE,
                                             DurabilityPolicy.TRANSIENT_LOCAL)
    q = compatible_qos([endpoint(latched), endpoint(reliable)])
    assert (q.reliability, q.durability) == (ReliabilityPolicy.RELIABLE,
                                             DurabilityPolicy.VOLATILE)
    q = compatible_qos([endpoint(latched), endpoint(qos_profile_sensor_data)])
    assert q.reliability == ReliabilityPolicy.BEST_EFFORT


def test_message_class_from_type_names():
    assert message_class("std_msgs/msg/String") is String
    assert message_class("sensor_msgs/JointState") is JointState


@pytest.mark.parametrize("bad", ["String", "std_msgs/msg/Nope", "no_pkg/msg/X",
                                 "std_msgs//String", "std_msgs/msg/__name__"])
def test_bad_type_names_are_clear_errors(bad):
    with pytest.raises(ValueError, match=re.escape(bad)):
        message_class(bad)
