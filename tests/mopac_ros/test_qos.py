"""rosbag2's offered QoS profiles: their YAML form and the profile matching every publisher."""

from __future__ import annotations

from mopac_ros.recorder.qos import QosProfile, adapted_qos, parse_qos_yaml, qos_yaml
from tests.mopac_ros.synthetic_runs import BEST_EFFORT


def test_qos_round_trip_and_adaptation():
    q = QosProfile(reliability="best_effort", durability="transient_local", depth=7,
                   deadline_ns=1_500_000_000)
    assert parse_qos_yaml(qos_yaml([q, QosProfile()])) == [q, QosProfile()]
    assert q.to_dict()["deadline"] == {"sec": 1, "nsec": 500_000_000}
    # integers as older rosbag2 versions wrote them
    old = QosProfile.from_dict({"history": 1, "depth": 3, "reliability": 2, "durability": 1,
                                "liveliness": 1})
    assert (old.history, old.reliability, old.durability) == ("keep_last", "best_effort",
                                                              "transient_local")
    mixed = adapted_qos([QosProfile(), BEST_EFFORT], depth=50)
    assert (mixed.reliability, mixed.durability, mixed.depth) == ("best_effort", "volatile", 50)
    latched = adapted_qos([QosProfile(durability="transient_local")] * 2)
    assert (latched.reliability, latched.durability) == ("reliable", "transient_local")
