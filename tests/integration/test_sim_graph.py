"""The main job end to end: `python -m bringup sim` (sim node rendering the camera, AprilTag
tracker, recorder, learner, env node as separate processes over real DDS) learns valve rotation
faster than real time and beats a random policy by a clear margin; its MCAP log opens with two
independent readers, holds every step, and trains an agent offline that the learner node loads.

The graph runs once per module (twice when its first run learns nothing: see the learning test);
the tests read what it left in the run folder.
"""

from __future__ import annotations

import os
import subprocess
import sys
from collections import Counter
from pathlib import Path

import pytest
import yaml

from tests.conftest import fresh_domain_id
from tests.integration.valve_run import (
    assert_learned,
    learning,
    logged_episodes,
    mcap_folder,
    progress,
)
from tests.ros_helpers import NodeProcess, ros_env, wait_until

# Epochs of the run; learning is asserted from 8 on (fewer: a quick smoke run of the graph, the
# log and offline training while developing). On the valve scene since its finger-trap fix the
# graph's learning took off at epochs 7-8 in two draws (4-6 before), so the test runs 10.
EPOCHS = int(os.environ.get("SIM_GRAPH_EPOCHS", "10"))
GRAPH_TIMEOUT = 3000  # s; 8 epochs took 22-25 min beside other jobs on the 2-core machine
pytestmark = pytest.mark.timeout(GRAPH_TIMEOUT + 600)  # the module's graph runs in a test's setup


def run_graph(run: Path, seed: int) -> Path:
    """`python -m bringup sim` into `run` with learner and sim seeded `seed`; the run folder."""
    cmd = [sys.executable, "-m", "bringup", "sim", "--run-dir", str(run),
           "--set", f"learner.epochs={EPOCHS}", "--set", f"learner.seed={seed}",
           "--set", f"sim.seed={seed}", "--set", "sim.camera_rate=2.0",
           "--set", "sim.real_time_factor=3.0"]
    result = subprocess.run(cmd, env=ros_env(fresh_domain_id()), capture_output=True, text=True,
                            timeout=GRAPH_TIMEOUT, check=False)
    assert result.returncode == 0, result.stdout[-6000:] + result.stderr[-3000:]
    return run


@pytest.fixture(scope="module")
def sim_run(tmp_path_factory) -> Path:
    return run_graph(tmp_path_factory.mktemp("sim") / "run", seed=1)


@pytest.mark.timeout(2 * GRAPH_TIMEOUT + 600)
def test_sim_profile_learns_valve_rotation(sim_run, tmp_path_factory):
    """A run of the graph is one random draw (the graph's timing decides which policy acts on
    which step), and a draw can fail for a reason of its own: in one CI run, on the valve scene
    before its finger-trap fix (docs/simulation.md), the fingers came to rest on top of the
    spokes in the first episode and from the second on the valve travelled 0.0-0.3 rad per
    episode under the same seeded random actions that turned it 7-13 rad in other runs. So a failed
    first draw is followed by a second one with other seeds, and the test fails when both fail
    to learn: with independent draws it fails a working learner with the square of one draw's
    failure rate, a learner that learns nothing every time."""
    rows = progress(sim_run)
    assert len(rows) == EPOCHS
    assert (sim_run / "learning_curve.png").stat().st_size > 10_000
    if EPOCHS < 8:
        pytest.skip(f"SIM_GRAPH_EPOCHS={EPOCHS}: too short a run to learn in")
    learned, line = learning(rows)
    print(f"seed 1: {line}")
    if not learned:
        assert_learned(progress(run_graph(tmp_path_factory.mktemp("sim_seed2") / "run", seed=2)))


def test_the_run_log_opens_with_rosbags_and_mcap_ros2_and_holds_every_step(sim_run):
    from mcap_ros2.reader import read_ros2_messages

    folder = mcap_folder(sim_run)
    counts, per_episode, lengths = logged_episodes(folder)
    for topic in ("/mopac/transition", "/mopac/observation", "/mopac/action", "/hand/command",
                  "/hand/joint_states", "/valve/joint_states", "/camera/image_raw",
                  "/object/visible", "/clock", "/mopac/episode", "/mopac/learner/status"):
        assert counts[topic] > 0, (topic, sorted(counts))
    assert len(lengths) >= EPOCHS * 7 - 1
    assert {e: per_episode[e] for e in lengths} == lengths  # every step of every episode logged

    mcap_counts: Counter = Counter()
    for path in sorted(folder.glob("*.mcap")):
        for item in read_ros2_messages(str(path)):
            assert item.ros_msg is not None
            mcap_counts[item.channel.topic] += 1
    assert mcap_counts == counts

    info = yaml.safe_load((folder / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    qos = {t["topic_metadata"]["name"]: t["topic_metadata"]["offered_qos_profiles"]
           for t in info["topics_with_message_count"]}
    assert all(qos[topic] for topic in counts), qos


def test_offline_training_on_the_run_warm_starts_the_learner_node(sim_run, tmp_path):
    out = tmp_path / "offline"
    subprocess.run([sys.executable, "-m", "mopac_ros.offline", "train", str(mcap_folder(sim_run)),
                    "--algo", "mopac", "--out", str(out), "--set", "updates_per_step=2",
                    "--set", "rollout_start_states=200"], check=True, timeout=900)
    learned_online = int(progress(sim_run)[-1]["env_steps"])
    online = tmp_path / "online"
    # the offline run's overrides are not the node's defaults: take the checkpoint's settings
    with NodeProcess("mopac_ros.learner", fresh_domain_id(),
                     {"init_from": str(out), "run_dir": str(online),
                      "keep_checkpoint_settings": True}) as node:
        wait_until(lambda: "ready: acting" in node.output() or not node.alive(), 300,
                   what=node.output())
        assert node.alive(), node.output()
    assert node.proc.returncode == 0, node.output()
    steps = int(node.output().split("warm-started from")[1].split(":")[1].split()[0])
    assert steps >= learned_online, node.output()  # every learning step of the run, from the log
    assert (online / "checkpoint.pt").exists()  # saved there on shutdown
