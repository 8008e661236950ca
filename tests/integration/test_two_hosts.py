"""The graph split over two hosts: `python -m bringup sim --except learner` (sim, tracker,
recorder, env) in one network namespace and `--only learner` in another, joined by a veth pair,
discovery SUBNET on an explicit domain, UDP only: everything between the two crosses the veth.
The learner on its own host trains on every step the robot's host sends, every step of every
episode is logged on the robot's host, and what crosses is data (observations, actions,
transitions, status), not weights. That the graph learns is the one-host test's
(test_sim_graph.py): the learner's code is the same, only the transport differs, and a learning
run here would be a second one beside it in the suite. `TWO_HOST_EPOCHS=7` makes this one a
learning run too, asserted as there (two 7-epoch runs over the veth learned: 9.09 and 3.88 rad
at epoch 6 against random 0.17 +- 0.87).

Needs root for the namespaces (tests/netns.py): skipped with its reason elsewhere, a failure
where MOPAC_REQUIRE_NETNS is set (CI sets it).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from tests.conftest import fresh_domain_id
from tests.integration.valve_run import (
    assert_learned,
    logged_episodes,
    mcap_folder,
    progress,
    training_steps_per_epoch,
)
from tests.netns import NO_SHARED_MEMORY, TwoHosts, unavailable
from tests.ros_helpers import NodeProcess, ros_env, wait_until

EPOCHS = int(os.environ.get("TWO_HOST_EPOCHS", "2"))
LEARNING_EPOCHS = 6
"""from this many epochs on (TWO_HOST_EPOCHS=7: ~20 min) the test also asserts that the learner
learned, as the one-host test does"""
GRAPH_TIMEOUT = 2400  # s, like the one-host graph's
MAX_BYTES_PER_S = 250_000
"""veth traffic in both directions, discovery included, per wall second; measured ~61 kB/s, most
of it the sim's /clock (150 messages/s at 3x real time) and the learner's status"""
LEARNER_ENDPOINTS = {
    "publishes": {"/mopac/action", "/mopac/learner/status", "/diagnostics", "/rosout",
                  "/parameter_events"},
    "subscribes": {"/mopac/observation", "/mopac/transition", "/clock", "/parameter_events"}}
"""what the learner sends and takes: data and status, no weights (its topics are typed
std_msgs Float64MultiArray of an action's or a transition's size, and diagnostics)"""
ENDPOINTS_SCRIPT = """
import json, time, rclpy
rclpy.init()
node = rclpy.create_node("two_host_probe", enable_rosout=False)
ask = {"publishes": node.get_publisher_names_and_types_by_node,
       "subscribes": node.get_subscriber_names_and_types_by_node}
found, deadline = {}, time.monotonic() + 120
while time.monotonic() < deadline:  # until the learner and its acting endpoints are discovered
    rclpy.spin_once(node, timeout_sec=0.2)
    if "mopac_learner" in node.get_node_names():
        found = {k: dict(f("mopac_learner", "/")) for k, f in ask.items()}
        if "/mopac/action" in found["publishes"] and "/mopac/observation" in found["subscribes"]:
            break
print(json.dumps(found))
"""
"""run on the robot's host: the learner's topics as seen across the veth"""
pytestmark = pytest.mark.timeout(GRAPH_TIMEOUT + 600)


@pytest.fixture(scope="module")
def two_hosts(tmp_path_factory) -> dict:
    reason = unavailable()
    if reason:
        if os.environ.get("MOPAC_REQUIRE_NETNS"):
            pytest.fail(f"MOPAC_REQUIRE_NETNS is set but {reason}")
        pytest.skip(reason)
    base = tmp_path_factory.mktemp("two_hosts")
    domain = fresh_domain_id()
    env = ros_env(domain, **NO_SHARED_MEMORY)
    common = ["--domain", str(domain), "--set", "discovery_range=SUBNET"]
    with TwoHosts() as hosts:
        robot = NodeProcess("bringup", domain, env=env, prefix=hosts.prefix("robot"), args=[
            "sim", "--except", "learner", "--run-dir", str(base / "robot"), *common,
            "--set", "sim.seed=1", "--set", "sim.camera_rate=2.0"])
        learner = None
        try:
            wait_until(lambda: "started env" in robot.output() or not robot.alive(), 300,
                       interval=0.5, what="the robot's part to start")
            assert robot.alive(), robot.output()[-4000:]
            learner = NodeProcess("bringup", domain, env=env, prefix=hosts.prefix("learner"),
                                  args=["sim", "--only", "learner", "--run-dir",
                                        str(base / "learner"), *common,
                                        "--set", f"learner.epochs={EPOCHS}",
                                        "--set", "learner.seed=1"])
            wait_until(lambda: "ready: acting" in learner.output() or not learner.alive(), 600,
                       interval=0.5, what="the learner to be ready")
            probe = subprocess.run([*hosts.prefix("robot"), sys.executable, "-c",
                                    ENDPOINTS_SCRIPT], capture_output=True, text=True,
                                   env={**env, "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"},
                                   timeout=300, check=False)
            started = time.monotonic()
            wait_until(lambda: not learner.alive() or not robot.alive(), GRAPH_TIMEOUT,
                       interval=1.0, what="the learner's part to finish its epochs")
            seconds = time.monotonic() - started
            veth = hosts.veth_bytes("robot")
            learner_code = learner.stop(timeout=120)
            robot_code = robot.stop(timeout=180)  # it has no end of its own: Ctrl-C
        finally:
            for proc in (learner, robot):
                if proc is not None:
                    proc.stop(signal.SIGKILL)
    return {"robot": base / "robot", "learner": base / "learner", "veth_bytes": veth,
            "seconds": seconds, "endpoints": probe.stdout, "probe_err": probe.stderr,
            "robot_code": robot_code, "learner_code": learner_code,
            "robot_out": robot.output(), "learner_out": learner.output()}


def test_both_parts_start_on_their_host_and_end_in_order(two_hosts):
    assert two_hosts["learner_code"] == 0, two_hosts["learner_out"][-6000:]
    assert two_hosts["robot_code"] == 0, two_hosts["robot_out"][-6000:]
    robot, learner = two_hosts["robot_out"], two_hosts["learner_out"]
    assert "part of the graph: learner run(s) on another host; this part has no end of its own" \
        in robot
    assert "part of the graph: sim, tracker, recorder, env run(s) on another host" in learner
    assert "discovery SUBNET" in robot and "WARNING: discovery SUBNET: DDS here has no " \
        "authentication" in learner
    assert "started learner" not in robot and "started env" not in learner


def test_the_learner_on_its_own_host_trains_on_every_step_the_robot_sent(two_hosts):
    rows = progress(two_hosts["learner"])
    assert len(rows) == EPOCHS
    assert not (two_hosts["robot"] / "progress.csv").exists()  # the learner's files are its own
    sent = training_steps_per_epoch(mcap_folder(two_hosts["robot"]))[:EPOCHS]
    assert [int(r["env_steps"]) for r in rows] == sent
    assert sent[-1] >= EPOCHS * 250 * 0.9  # 5 training episodes of 50 steps per epoch, acted on
    for r in rows[1:]:  # the model and SAC trained on them (the first epoch may be warm-up)
        assert all(float(r[k]) == float(r[k]) for k in ("model/train_loss", "sac/q_loss")), r
    if EPOCHS >= LEARNING_EPOCHS:
        assert_learned(rows)


def test_every_step_is_logged_on_the_robot_host_and_the_traffic_is_small(two_hosts):
    counts, per_episode, lengths = logged_episodes(mcap_folder(two_hosts["robot"]))
    # the learner's topics came over the veth to the recorder
    assert counts["/mopac/action"] > 0 and counts["/mopac/learner/status"] > 0, counts
    assert len(lengths) >= EPOCHS * 7
    assert {e: per_episode[e] for e in lengths} == lengths
    rate = two_hosts["veth_bytes"] / two_hosts["seconds"]
    print(f"veth: {two_hosts['veth_bytes']} bytes in {two_hosts['seconds']:.0f} s, "
          f"{rate / 1e3:.1f} kB/s")
    assert 1_000 < rate < MAX_BYTES_PER_S


def test_the_learner_sends_and_takes_data_and_status_only(two_hosts):
    endpoints = json.loads(two_hosts["endpoints"] or "null")
    assert endpoints, two_hosts["probe_err"][-3000:]
    for kind, allowed in LEARNER_ENDPOINTS.items():
        topics = set(endpoints[kind])
        assert {"/mopac/action", "/mopac/observation"} & topics  # seen across the veth
        assert topics <= allowed, (kind, sorted(topics - allowed))
    types = {t for names in endpoints.values() for types in names.values() for t in types}
    assert types <= {"std_msgs/msg/Float64MultiArray", "diagnostic_msgs/msg/DiagnosticStatus",
                     "diagnostic_msgs/msg/DiagnosticArray", "rcl_interfaces/msg/Log",
                     "rcl_interfaces/msg/ParameterEvent", "rosgraph_msgs/msg/Clock"}, types
