"""Finger gaiting in sim with the tracker in the loop, through bringup: the sim node renders its
camera, the AprilTag tracker turns frames into the apple's pose in the palm frame, the env node
resets the apple with the sim's crane before every episode and builds gaiting observations from
the tracked pose, the learner acts and trains, the recorder logs it all (bringup/config/
sim_gaiting.yaml, shortened by --set: 2 training episodes of 10 steps, 1 evaluation episode).

The graph runs once per module; the tests read what it left in the run folder.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from std_msgs.msg import String
from std_srvs.srv import Trigger

from bringup.__main__ import module_exists
from bringup.profiles import CONFIG_DIR, load_profile
from mopac_ros import segments
from mopac_ros.tasks import GaitingTask
from tests.conftest import fresh_domain_id
from tests.ros_helpers import NodeProcess, RosProbe, run_profile, wait_until

PROFILE = CONFIG_DIR / "sim_gaiting.yaml"
EPISODE_STEPS = 10
LEARNER_OVERRIDES = ("[random_steps=20, epoch_length=20, model_train_freq=20, updates_per_step=1,"
                     " rollout_start_states=100, model.max_epochs=3, mpr.num_samples=10]")
GRAPH_TIMEOUT = 600  # s; ~65 s on the 2-core development machine beside other jobs
CRANE_CYCLE = ["lifting", "holding", "lowering", "releasing", "idle"]


def test_the_gaiting_profile_loads_with_the_tracker_params_file_and_the_dds_profile(tmp_path):
    p = load_profile(PROFILE, run_dir=str(tmp_path))
    assert all(module_exists(n.module) for n in p.nodes)
    assert p.exit_when.node == "learner" and p.nodes[-1].name == "env"
    assert Path(p.env["FASTRTPS_DEFAULT_PROFILES_FILE"]).is_file()
    tracker = p.node("tracker")
    params_file = Path(tracker.args[tracker.args.index("--params-file") + 1])
    assert params_file.name == "tracker_sim.yaml" and params_file.is_file()
    assert p.node("sim").parameters["render"] is True
    assert p.node("env").parameters["reset_object"] is True
    assert p.node("learner").parameters["task"] == "OpenHandGaiting-v0"


@pytest.fixture(scope="module")
def gaiting_run(tmp_path_factory) -> tuple[Path, str]:
    run = tmp_path_factory.mktemp("gaiting") / "run"
    sets = ["learner.epochs=1", f"env.episode_steps={EPISODE_STEPS}", "env.episodes_per_epoch=2",
            "env.eval_episodes=1", "learner.plot=false", f"learner.overrides={LEARNER_OVERRIDES}"]
    return run, run_profile(PROFILE, run, sets, fresh_domain_id(), GRAPH_TIMEOUT).stdout


def read_run(run: Path) -> dict[str, list]:
    """Messages of the run's MCAP log by topic (decoded by mcap-ros2-support), in log order."""
    from mcap_ros2.reader import read_ros2_messages

    topics = ("/crane/state", "/mopac/episode", "/mopac/transition", "/object/pose",
              "/sim/object_pose", "/diagnostics")
    (folder,) = sorted(run.glob("mcap_*"))
    messages: dict[str, list] = {t: [] for t in topics}
    for path in sorted(folder.glob("*.mcap")):
        for item in read_ros2_messages(str(path), topics=topics):
            messages[item.channel.topic].append(item.ros_msg)
    return messages


def test_episodes_run_after_crane_resets_on_the_tracked_pose(gaiting_run):
    run, stdout = gaiting_run
    log = read_run(run)
    # the crane ran its whole sequence before each of the 3 planned episodes and succeeded
    crane = [m.data for m in log["/crane/state"]]
    cycles = sum(crane[i:i + len(CRANE_CYCLE)] == CRANE_CYCLE for i in range(len(crane)))
    assert cycles >= 3 and "fault" not in crane, crane
    episodes = {int(v["episode"]): v for v in
                ({kv.key: kv.value for kv in m.values} for m in log["/mopac/episode"])}
    for e in range(3):
        assert int(episodes[e]["length"]) >= 1, episodes[e]
        assert not episodes[e]["end_reason"].startswith("reset failed"), episodes[e]
        assert int(episodes[e]["missed_actions"]) < int(episodes[e]["length"]), episodes[e]
    assert episodes[2]["evaluation"] == "true"
    # transitions: the gaiting observation (21), whose last element is the visible flag
    transitions = [segments.from_msg(m, segments.TRANSITION) for m in log["/mopac/transition"]]
    planned = [t for t in transitions if int(t["episode"][0]) < 3]
    assert len(planned) == sum(int(episodes[e]["length"]) for e in range(3))
    assert all(t["next_obs"].shape == (GaitingTask.observation_size,) for t in planned)
    visible = [t for t in planned if t["next_obs"][-1] == 1.0]
    assert len(visible) >= 0.5 * len(planned), [t["next_obs"][-1] for t in planned]
    # ... and their object offsets are the tracker's poses (not ground truth, not the nominal)
    task = GaitingTask()
    tracked = np.array([[m.pose.position.x, m.pose.position.y, m.pose.position.z]
                        for m in log["/object/pose"]])
    for t in visible:
        position = task.nominal_position + task.position_scale * t["next_obs"][12:15]
        assert np.min(np.linalg.norm(tracked - position, axis=1)) < 1e-9
    # the tracker's poses agree with the sim's ground truth at the same stamps
    truth = {(m.header.stamp.sec, m.header.stamp.nanosec): m.pose.position
             for m in log["/sim/object_pose"]}
    errors = [np.linalg.norm([p.x - q.x, p.y - q.y, p.z - q.z]) for m in log["/object/pose"]
              if (q := truth.get((m.header.stamp.sec, m.header.stamp.nanosec))) is not None
              for p in [m.pose.position]]
    assert len(errors) >= 50 and np.median(errors) < 0.003, np.percentile(errors, [50, 95])
    # the env node's own report: the episodes and transitions, no sensor message dropped
    env = [{kv.key: kv.value for kv in s.values} for m in log["/diagnostics"]
           for s in m.status if s.name == "mopac_env"]
    assert int(env[-1]["episodes"]) >= 3 and int(env[-1]["transitions"]) >= len(planned)
    assert env[-1]["dropped_sensor_messages"] == "0"
    # the main job's end shut the graph down in order: the sim exited on SIGINT, not killed
    assert re.search(r"\] +sim +actuator +exit 0 after SIGINT", stdout), stdout[-3000:]


def test_sigint_during_a_crane_reset_ends_the_sim_node_promptly(ros_domain_id):
    """A /crane/reset in progress (its service call waiting in an executor thread) does not
    keep the sim from exiting on SIGINT."""
    params = {"scene": "gaiting", "render": False, "real_time_factor": 1.0}
    node = NodeProcess("mopac_ros.sim", ros_domain_id, params=params)
    with node, RosProbe(ros_domain_id) as probe:
        crane = probe.collect("/crane/state", String, 10)
        client = probe.node.create_client(Trigger, "/crane/reset")
        wait_until(client.service_is_ready, 60, what="/crane/reset")
        future = client.call_async(Trigger.Request())
        wait_until(lambda: crane and crane[-1].data == "lifting", 30, what="the crane lifting")
        code = node.stop(timeout=10.0)  # SIGINT, SIGKILL after 10 s
        assert not future.done() or not future.result().success
    assert code == 0, node.output()
