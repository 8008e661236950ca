"""The labelled Float64MultiArray layout: round trips through a real std_msgs message."""

import numpy as np
import pytest

from mopac_ros import segments
from mopac_ros.segments import SegmentError


def test_round_trip_through_message_keeps_names_sizes_and_values():
    values = {"obs": np.arange(5.0), "action": [0.5, -0.5, 1.0, 0.0], "reward": 0.25, "step": 7}
    msg = segments.to_msg(segments.pack(values))
    assert [d.label for d in msg.layout.dim] == ["obs", "action", "reward", "step"]
    assert [d.stride for d in msg.layout.dim] == [5, 9, 10, 11]
    out = segments.from_msg(msg, expected=("obs", "action"), expected_sizes={"action": 4})
    np.testing.assert_array_equal(out["obs"], np.arange(5.0))
    assert out["reward"][0] == 0.25 and out["step"][0] == 7


@pytest.mark.parametrize(("labels", "sizes", "data", "match"), [
    (["obs"], [3], [1.0, 2.0], "add up"),
    (["obs", "action"], [2], [1.0, 2.0], "labels"),
    (["obs"], [2], [1.0, float("nan")], "non-finite"),
    (["obs"], [2], [1.0, 2.0], "missing"),
])
def test_malformed_layouts_raise_a_clear_error(labels, sizes, data, match):
    with pytest.raises(SegmentError, match=match):
        segments.unpack(labels, sizes, data, expected=("obs", "action"))


def test_wrong_segment_size_is_rejected():
    with pytest.raises(SegmentError, match="expected 4"):
        segments.unpack(["action"], [3], [0.0, 0.0, 0.0], expected_sizes={"action": 4})
