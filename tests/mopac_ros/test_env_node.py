"""The environment node against the real sim node over real DDS, with this test as the learner:
malformed, NaN and out-of-range actions never reach /hand/command; missed steps are marked;
a stopped sim ends the episode and the node waits for it to come back; after an e-stop or a
torque loss it waits for the operator's `python -m bringup enable`."""

from __future__ import annotations

import math
import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Float64MultiArray, MultiArrayDimension

from mopac_ros import segments
from mopac_ros.tasks import MOTOR_NAMES, SIM_MOTOR_LIMITS
from tests.ros_helpers import NodeProcess, RosProbe, ros_env, wait_until

LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)

SIM = {"render": False, "real_time_factor": 1.0, "joint_state_rate": 50.0}
ENV = {"use_sim_time": True, "episode_steps": 8, "eval_episodes": 0, "home_time": 0.2,
       "action_timeout": 0.15, "wait_for_training": False}


def _action(values, step) -> Float64MultiArray:
    return segments.to_msg(segments.pack({"action": values, "step": step}))


def _reply(obs_msg: Float64MultiArray) -> Float64MultiArray | None:
    """Cycle per step: good, NaN, wrong size, unlabelled garbage, out of range, no reply."""
    step = int(segments.from_msg(obs_msg)["step"][0])
    kind = step % 6
    if kind == 0:
        return _action([0.5, -0.5, 0.25, -0.25], step)
    if kind == 1:
        return _action([0.0, math.nan, 0.0, 0.0], step)
    if kind == 2:
        return _action([0.1, 0.1, 0.1], step)
    if kind == 3:
        msg = Float64MultiArray(data=[1.0, 2.0, 3.0, 4.0, float(step)])
        msg.layout.dim.append(MultiArrayDimension(label="action", size=9, stride=9))
        return msg
    if kind == 4:
        return _action([5.0, -7.0, 1e6, -1e6], step)
    return None


@pytest.fixture
def graph(ros_domain_id):
    with RosProbe(ros_domain_id) as probe:
        commands = probe.collect("/hand/command", JointState)
        transitions = probe.collect("/mopac/transition", Float64MultiArray, 100)
        episodes = probe.collect("/mopac/episode", DiagnosticStatus, 100)
        action_pub = probe.node.create_publisher(Float64MultiArray, "/mopac/action", 100)

        def on_obs(msg):
            reply = _reply(msg)
            if reply is not None:
                action_pub.publish(reply)

        probe.node.create_subscription(Float64MultiArray, "/mopac/observation", on_obs, 100)
        sim = NodeProcess("mopac_ros.sim", ros_domain_id, SIM)
        env = NodeProcess("mopac_ros.env", ros_domain_id, {**ENV, "episodes": 0})
        try:
            yield SimpleNamespace(sim=sim, env=env, commands=commands,
                                  transitions=transitions, episodes=episodes)
        finally:
            env.stop()
            sim.stop()


def test_bad_actions_never_reach_the_hand_and_missed_steps_are_marked(graph):
    env, commands, transitions, episodes = graph.env, graph.commands, graph.transitions, \
        graph.episodes
    wait_until(lambda: len(episodes) >= 2 and len(transitions) >= 16, 240,
               what=f"two episodes\n{env.output()}")
    low = np.array([SIM_MOTOR_LIMITS[n][0] for n in MOTOR_NAMES])
    high = np.array([SIM_MOTOR_LIMITS[n][1] for n in MOTOR_NAMES])
    for cmd in list(commands):
        goals = np.array(cmd.position)
        assert list(cmd.name) == list(MOTOR_NAMES)
        assert np.all(np.isfinite(goals)) and np.all(goals >= low - 1e-9)
        assert np.all(goals <= high + 1e-9)
    rows = [segments.from_msg(m) for m in list(transitions)]
    assert len(rows) >= 16
    good = [r for r in rows if int(r["step"][0]) % 6 in (0, 4)]
    for row in rows:
        kind = int(row["step"][0]) % 6
        if kind not in (0, 4):  # NaN, wrong size, garbage, no reply: never a valid step
            assert row["valid"][0] == 0.0, row
        assert np.all(np.abs(row["action"]) <= 1.0)
        if kind == 0 and row["valid"][0]:
            np.testing.assert_allclose(row["action"], [0.5, -0.5, 0.25, -0.25])
    # a good reply can miss its deadline on a loaded machine, but most arrive in time
    assert sum(r["valid"][0] for r in good) >= len(good) / 2, good
    summary = {kv.key: kv.value for kv in episodes[0].values}
    assert summary["length"] == "8" and summary["end_reason"] == "time limit"
    assert int(summary["missed_actions"]) >= 4
    assert env.alive()


def test_a_stopped_sim_ends_the_episode_and_the_env_waits_for_it(graph, ros_domain_id):
    env, transitions, episodes = graph.env, graph.transitions, graph.episodes
    wait_until(lambda: len(transitions) >= 3, 180, what=f"transitions\n{env.output()}")
    graph.sim.stop()
    wait_until(lambda: any("stopped" in e.message for e in list(episodes)), 60,
               what=f"an episode ended by stale sensors\n{env.output()}")
    assert env.alive()
    before = len(transitions)
    restarted = NodeProcess("mopac_ros.sim", ros_domain_id, SIM)
    try:
        wait_until(lambda: len(transitions) >= before + 3, 180,
                   what=f"transitions after the sim came back\n{env.output()}")
    finally:
        restarted.stop()


def test_a_failed_reset_ends_the_episode_with_its_reason_and_the_node_keeps_running(
        ros_domain_id):
    with RosProbe(ros_domain_id) as probe:
        episodes = probe.collect("/mopac/episode", DiagnosticStatus, 100)
        probe.node.create_publisher(Float64MultiArray, "/mopac/action", 10)  # a "learner"
        probe.node.create_subscription(Float64MultiArray, "/mopac/observation", lambda m: None,
                                       10)
        probe.collect("/mopac/transition", Float64MultiArray, 10)
        with NodeProcess("mopac_ros.sim", ros_domain_id, SIM), \
                NodeProcess("mopac_ros.env", ros_domain_id, {
                    **ENV, "reset_object": True, "wait_for_training": False}) as env:
            wait_until(lambda: len(episodes) >= 2, 180, what=f"two episodes\n{env.output()}")
            assert env.alive(), env.output()
    summary = {kv.key: kv.value for kv in episodes[0].values}
    assert summary["length"] == "0"  # no step of a reset-less episode is taken
    assert summary["end_reason"] == "reset failed: no crane in scene valve", summary


def _status(diagnostics: list, name: str) -> list[DiagnosticStatus]:
    """Every status called `name` in the /diagnostics messages received so far, in order."""
    return [st for msg in list(diagnostics) for st in msg.status if st.name == name]


def _values(status: DiagnosticStatus) -> dict[str, str]:
    return {kv.key: kv.value for kv in status.values}


def test_after_an_estop_or_torque_loss_the_env_waits_for_the_operator(ros_domain_id):
    """E-stop: the episode is interrupted; released, the hand stays off and no transition or
    episode flows while /diagnostics says the node waits for the operator; `python -m bringup
    enable` resumes it with a new episode from the home pose. A torque loss alike: the env
    never switches torque on itself."""
    with RosProbe(ros_domain_id) as probe:
        transitions = probe.collect("/mopac/transition", Float64MultiArray, 1000)
        episodes = probe.collect("/mopac/episode", DiagnosticStatus, 100)
        diagnostics = probe.collect("/diagnostics", DiagnosticArray, 100)
        action_pub = probe.node.create_publisher(Float64MultiArray, "/mopac/action", 100)
        probe.node.create_subscription(  # a learner that always answers in range
            Float64MultiArray, "/mopac/observation",
            lambda m: action_pub.publish(_action([0.3, 0.2, 0.1, 0.4],
                                                 int(segments.from_msg(m)["step"][0]))), 100)

        def rows() -> list[dict]:
            return [segments.from_msg(m) for m in list(transitions)]

        def env_waits(text: str, **values: str):
            def check():
                statuses = _status(diagnostics, "mopac_env")
                last = statuses[-1] if statuses else None
                return last and text in last.message and all(
                    _values(last).get(k) == v for k, v in values.items())
            return check

        def enable(*args: str) -> subprocess.CompletedProcess:
            return subprocess.run([sys.executable, "-m", "bringup", "enable", *args],
                                  env=ros_env(ros_domain_id), capture_output=True, text=True,
                                  timeout=120)

        with NodeProcess("mopac_ros.sim", ros_domain_id, SIM) as sim, \
                NodeProcess("mopac_ros.env", ros_domain_id, {**ENV, "episodes": 0}) as env:
            wait_until(lambda: sum(r["valid"][0] for r in rows()) >= 3, 240,
                       what=f"valid transitions\n{env.output()}")
            estop = probe.publisher("/estop", Bool, LATCHED, subscribers=2)  # sim and env
            estop.publish(Bool(data=True))
            wait_until(env_waits("waiting for the operator: e-stop", estop="True"), 60,
                       what=f"the env waiting on the e-stop\n{env.output()}")
            wait_until(lambda: any("interrupted" in e.message for e in list(episodes)), 60,
                       what=f"the interrupted episode\n{env.output()}")
            [stopped] = [e for e in list(episodes) if "interrupted" in e.message]
            assert stopped.message == "interrupted: e-stop"
            interrupted = int(_values(stopped)["episode"])

            estop.publish(Bool(data=False))
            wait_until(env_waits("waiting for the operator: torque off", estop="False",
                                 torque="off"), 60,
                       what=f"the env waiting for re-enabling\n{env.output()}")
            held, ended = len(transitions), len(episodes)
            seen = len(_status(diagnostics, "mopac_env"))
            wait_until(lambda: len(_status(diagnostics, "mopac_env")) >= seen + 3, 60,
                       what="three more seconds of env diagnostics")
            assert all("waiting for the operator" in st.message
                       for st in _status(diagnostics, "mopac_env")[seen:])
            assert (len(transitions), len(episodes)) == (held, ended)
            assert all(_values(st)["torque"] == "off" for st in _status(diagnostics, "sim")[-3:])

            result = enable()
            assert result.returncode == 0, result.stderr
            assert result.stdout.strip() == "/hand/enable true: torque on"
            wait_until(lambda: sum(r["valid"][0] for r in rows()[held:]) >= 3, 120,
                       what=f"valid transitions after re-enabling\n{env.output()}")
            resumed = rows()[held:]
            assert all(int(r["episode"][0]) > interrupted for r in resumed)
            assert "episodes go on from the home pose" in env.output()

            result = enable("--off")  # a torque loss: the env waits, and never re-enables
            assert result.returncode == 0, result.stderr
            wait_until(env_waits("waiting for the operator: torque off", torque="off"), 60,
                       what=f"the env waiting after the torque loss\n{env.output()}")
            seen = len(_status(diagnostics, "sim"))
            wait_until(lambda: len(_status(diagnostics, "sim")) >= seen + 2, 60,
                       what="two seconds for the last transitions on their way")
            held, seen = len(transitions), seen + 2
            wait_until(lambda: len(_status(diagnostics, "sim")) >= seen + 3, 60,
                       what="three more seconds of sim diagnostics")
            assert all(_values(st)["torque"] == "off" for st in _status(diagnostics, "sim")[seen:])
            assert len(transitions) == held
            assert env.alive() and sim.alive()


def test_a_stall_shows_as_a_warning_on_the_diagnostics(ros_domain_id):
    """The loop's stall watch (tested in test_episode_loop.py) reaches /diagnostics: with
    `stall_travel` above anything the valve can turn in an episode, a hand that swings its goals
    end to end is reported stalled after `stall_episodes`, as a WARN with the count."""
    with RosProbe(ros_domain_id) as probe:
        diagnostics = probe.collect("/diagnostics", DiagnosticArray, 100)
        probe.collect("/mopac/transition", Float64MultiArray, 100)  # the env waits for a listener
        action_pub = probe.node.create_publisher(Float64MultiArray, "/mopac/action", 100)

        def swing(msg):
            step = int(segments.from_msg(msg)["step"][0])
            action_pub.publish(_action([1.0 if step % 2 else -1.0] * 4, step))

        probe.node.create_subscription(Float64MultiArray, "/mopac/observation", swing, 100)

        def stalled():
            statuses = _status(diagnostics, "mopac_env")
            return statuses and statuses[-1].message.startswith("valve stalled: 2 episodes")

        with NodeProcess("mopac_ros.sim", ros_domain_id, SIM), \
                NodeProcess("mopac_ros.env", ros_domain_id,
                            {**ENV, "episodes": 0, "stall_episodes": 2,
                             "stall_travel": 1000.0}) as env:
            wait_until(stalled, 240, what="a stall on /diagnostics")
            last = _status(diagnostics, "mopac_env")[-1]
            assert last.level == DiagnosticStatus.WARN
            assert int(_values(last)["stalled_episodes"]) >= 2
            assert "valve stalled" in env.output()
