"""A SIGKILLed supervisor takes its graph with it (the parent-death signal): every node gets the
SIGTERM it handles, so actuators torque off, the learner saves, the recorder closes a readable
MCAP file; nothing keeps running unsupervised."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray

from bringup.profiles import CONFIG_DIR
from openhand_driver.emulated_bus import EmulatedBus
from openhand_driver.motors import default_hand
from tests.bringup.conftest import _alive
from tests.openhand_driver.emulation import LATENCY_MS
from tests.ros_helpers import RosProbe, wait_until

EXIT_DEADLINE = 120.0  # s for every node to finish its shutdown path (the learner saves)
pytestmark = pytest.mark.timeout(900)


def kill_supervisor_and_wait_for_the_nodes(b) -> None:
    pids = b.started_pids()
    assert pids and all(_alive(p) for p in pids), b.output()
    os.kill(b.proc.pid, signal.SIGKILL)
    b.proc.wait(10)
    wait_until(lambda: not any(_alive(p) for p in pids), EXIT_DEADLINE,
               what="every node of the killed supervisor to exit")


def read_back(folder: Path) -> dict[str, int]:
    """Messages per topic of the recorder's rosbag2 folder, read with rosbags and with mcap_ros2
    (both need the file's summary and metadata.yaml, written only when the recorder closes)."""
    from mcap_ros2.reader import read_ros2_messages
    from rosbags.highlevel import AnyReader

    counts: dict[str, int] = {}
    with AnyReader([folder]) as reader:
        for conn, _, raw in reader.messages():
            reader.deserialize(raw, conn.msgtype)
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
    mcap_counts: dict[str, int] = {}
    for path in sorted(folder.glob("*.mcap")):
        for item in read_ros2_messages(str(path)):
            mcap_counts[item.channel.topic] = mcap_counts.get(item.channel.topic, 0) + 1
    assert mcap_counts == counts
    return counts


def test_killed_supervisor_stops_the_sim_graph_learner_saves_recorder_closes(bringup):
    b = bringup(["--set", "sim.camera_rate=2.0"], config=CONFIG_DIR / "sim.yaml")
    b.wait_for("[env] [INFO]", 300)
    wait_until(lambda: "episode 1 (train)" in b.output(), 300, what=f"an episode\n{b.output()}")
    killed_at = time.time()
    kill_supervisor_and_wait_for_the_nodes(b)
    checkpoint = b.run_dir / "checkpoint.pt"
    assert checkpoint.exists() and checkpoint.stat().st_mtime >= killed_at  # saved on SIGTERM
    (folder,) = b.run_dir.glob("mcap_*")
    counts = read_back(folder)
    assert counts.get("/mopac/transition", 0) >= 50, counts  # at least the first episode


def recorded(diagnostics: list, topic: str) -> int:
    """Messages of `topic` the recorder reports in its latest /diagnostics, else 0."""
    for msg in reversed(diagnostics):
        for status in msg.status:
            values = {kv.key: kv.value for kv in status.values}
            if topic in values:
                return int(values[topic])
    return 0


def test_killed_supervisor_leaves_the_hand_torque_off(bringup, tmp_path, ros_domain_id):
    ids = [m.servo_id for m in default_hand()]
    profile = tmp_path / "hand.yaml"
    profile.write_text(yaml.safe_dump({"profile": "hand", "nodes": [
        {"name": "hand_driver", "module": "openhand_driver.hand_driver", "role": "actuator",
         "parameters": {"port": "PORT", "rate": 50.0, "latency_timer": LATENCY_MS}},
        {"name": "recorder", "module": "mopac_ros.recorder", "role": "recorder",
         "parameters": {"run_dir": "${run_dir}/mcap", "topics": ["/hand/joint_states"]}}]}))
    with EmulatedBus(ids) as bus:
        profile.write_text(profile.read_text().replace("PORT", bus.path))
        b = bringup(config=profile)
        wait_until(lambda: all(bus.servo(i).torque_on for i in ids), 60,
                   what=f"torque on (enable_on_start)\n{b.output()}")
        with RosProbe(ros_domain_id) as probe:
            diagnostics = probe.collect("/diagnostics", DiagnosticArray)
            wait_until(lambda: recorded(diagnostics, "/hand/joint_states"), 60,
                       what=f"the recorder's first joint states\n{b.output()}")
        kill_supervisor_and_wait_for_the_nodes(b)
        # the emulator thread may still be taking in the driver's last packets
        wait_until(lambda: not any(bus.servo(i).torque_on for i in ids), 10, what="torque off")
    assert read_back(b.run_dir / "mcap").get("/hand/joint_states", 0) > 0
