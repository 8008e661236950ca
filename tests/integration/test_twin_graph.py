"""The `twin` profile: the real profile's nodes (hand driver, valve encoder, tracker, crane,
recorder, learner, env) over the hardware twin's emulated Dynamixel buses and rendered camera,
at real time, started by bringup (bringup/config/twin.yaml).

Three graphs: the whole profile on the valve, shortened by --set (2 training episodes of 10
steps, 1 evaluation episode); the hardware nodes alone under a scripted valve policy, with an
injected overload, an e-stop and a SIGINT; the whole profile on gaiting (the apple dropped and
brought back by the crane's winch). Each graph is one bringup process; every wait polls a
condition with a generous deadline.
"""

from __future__ import annotations

import re
import signal
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, String
from std_srvs.srv import SetBool, Trigger

from bringup.profiles import CONFIG_DIR
from mopac_ros import segments
from mopac_ros.tasks import MOTOR_NAMES, GaitingTask
from tests.conftest import fresh_domain_id
from tests.integration.test_gaiting_graph import LEARNER_OVERRIDES
from tests.ros_helpers import RosProbe, ros_env, run_profile, seconds, wait_until

PROFILE = CONFIG_DIR / "twin.yaml"
GRAPH_TIMEOUT = 900  # s for a whole bringup run on a loaded 2-core machine
SHORT = ["learner.epochs=1", "env.episode_steps=10", "env.episodes_per_epoch=2",
         "env.eval_episodes=1", "learner.plot=false", f"learner.overrides={LEARNER_OVERRIDES}"]
GAITING = ["twin.scene=gaiting", "env.scene=gaiting", "env.reset_object=true",
           "learner.task=OpenHandGaiting-v0"]
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
HAND_IDS = (10, 11, 12, 13)
WINCH_ID = 20


def bringup(run: Path, sets: list[str], config: Path = PROFILE) -> subprocess.CompletedProcess:
    return run_profile(config, run, sets, fresh_domain_id(), GRAPH_TIMEOUT)


def read_run(run: Path, topics: tuple[str, ...]) -> dict[str, list]:
    """(log time in ns, message) pairs of the run's MCAP log by topic, in log order."""
    from mcap_ros2.reader import read_ros2_messages

    (folder,) = sorted(run.glob("mcap_*"))
    messages: dict[str, list] = {t: [] for t in topics}
    for path in sorted(folder.glob("*.mcap")):
        for item in read_ros2_messages(str(path), topics=topics):
            messages[item.channel.topic].append((item.log_time_ns, item.ros_msg))
    return messages


def torque_at_exit(run: Path) -> dict[int, bool]:
    """The twin's last report: every servo's Torque Enable when the twin got its SIGINT."""
    line = re.findall(r"servo torque at exit: (.*)", (run / "logs" / "twin.log").read_text())[-1]
    return {int(i): state == "on" for i, state in (item.split() for item in line.split(", "))}


def assert_encoder_follows_the_twin(encoder: list[JointState], truth: list[JointState],
                                    moved: float, latency: float = 0.025) -> None:
    """The valve encoder node's angles against the twin's valve joint: each reading is an angle
    the valve had within `latency` s of the reading's stamp. Both stamps are taken by busy
    processes (the encoder's after a bus round trip, the twin's after a physics step), so on a
    loaded machine they are some ms apart; at the valve's few rad/s a fixed-time comparison
    would measure that, not the encoder."""
    t_truth = np.array([seconds(m.header.stamp) for m in truth])
    valve = np.array([m.position[list(m.name).index("valve")] for m in truth])
    assert np.ptp(valve) > moved, np.ptp(valve)
    inside = [m for m in encoder if t_truth[0] <= seconds(m.header.stamp) <= t_truth[-1]]
    assert len(inside) > 100
    errors = []
    for m in inside:
        t = seconds(m.header.stamp)
        lo, hi = t - latency, t + latency
        near = np.concatenate([valve[(t_truth >= lo) & (t_truth <= hi)],
                               np.interp([lo, hi], t_truth, valve)])
        errors.append(max(0.0, near.min() - m.position[0], m.position[0] - near.max()))
    assert np.median(errors) < 0.01 and np.percentile(errors, 95) < 0.05, \
        np.percentile(errors, [50, 95, 100])


# ---- the whole profile on the valve -------------------------------------------------------
@pytest.fixture(scope="module")
def valve_run(tmp_path_factory) -> tuple[Path, str]:
    run = tmp_path_factory.mktemp("twin_valve") / "run"
    return run, bringup(run, SHORT).stdout


def test_the_real_graph_learns_on_the_twin_and_leaves_every_servo_torque_off(valve_run):
    run, stdout = valve_run
    log = read_run(run, ("/mopac/episode", "/mopac/transition", "/valve/joint_states",
                         "/twin/joint_states"))
    episodes = {int(v["episode"]): v for v in
                ({kv.key: kv.value for kv in m.values} for _, m in log["/mopac/episode"])}
    assert all(int(episodes[e]["length"]) >= 1 for e in range(3)), episodes
    assert episodes[2]["evaluation"] == "true"
    transitions = [segments.from_msg(m, segments.TRANSITION) for _, m in log["/mopac/transition"]]
    planned = [t for t in transitions if int(t["episode"][0]) < 3]
    assert len(planned) == sum(int(episodes[e]["length"]) for e in range(3))
    assert sum(t["valid"][0] for t in planned) >= len(planned) / 2  # the learner acted
    # the valve angle the encoder node read over Protocol 2.0 is the twin's valve joint
    assert_encoder_follows_the_twin([m for _, m in log["/valve/joint_states"]],
                                    [m for _, m in log["/twin/joint_states"]], moved=0.0)
    # shut down in order, the twin last: the drivers had switched every servo off
    order = re.findall(r"\[bringup\] stopping (\w+):", stdout)
    assert order == ["controller", "actuator", "sensor", "recorder", "hardware"], order
    assert re.search(r"\] +twin +hardware +exit 0 after SIGINT", stdout), stdout[-3000:]
    assert torque_at_exit(run) == {i: False for i in (1, *HAND_IDS, WINCH_ID)}


# ---- the hardware nodes alone: scripted policy, overload, e-stop, SIGINT ------------------
def hardware_profile(path: Path) -> Path:
    """The twin profile's twin, hand driver, valve encoder and crane, running until SIGINT."""
    data = yaml.safe_load(PROFILE.read_text())
    data["nodes"] = [n for n in data["nodes"]
                     if n["name"] in ("twin", "hand_driver", "valve_encoder", "crane")]
    data["nodes"][0]["parameters"]["render"] = False
    del data["exit_when"]
    path.write_text(yaml.safe_dump(data))
    return path


class TwinWatch:
    """The latest report of the twin and of each hand driver status, from /diagnostics."""

    def __init__(self, probe: RosProbe) -> None:
        self.status: dict[str, dict] = {}
        probe.node.create_subscription(DiagnosticArray, "/diagnostics", self._on, 50)

    def _on(self, msg: DiagnosticArray) -> None:
        for s in msg.status:
            self.status[s.name] = {"level": s.level, "message": s.message,
                                   **{kv.key: kv.value for kv in s.values}}

    def torque(self, servo_id: int) -> bool | None:
        report = self.status.get("twin", {}).get(f"servo_{servo_id}")
        return None if report is None else report.startswith("torque on")

    def torques(self, ids: tuple[int, ...], on: bool) -> bool:
        return all(self.torque(i) is on for i in ids)


def pace(period: float) -> None:
    """The scripted policy's control period (not a wait for anything)."""
    threading.Event().wait(period)


def test_scripted_valve_policy_overload_estop_and_sigint_on_the_real_drivers(tmp_path):
    run = tmp_path / "run"
    cmd = [sys.executable, "-m", "bringup", "--config",
           str(hardware_profile(tmp_path / "hardware.yaml")), "--run-dir", str(run)]
    domain = fresh_domain_id()
    out = (tmp_path / "bringup.out").open("w")
    graph = subprocess.Popen(cmd, env=ros_env(domain), stdout=out, stderr=subprocess.STDOUT)
    try:
        with RosProbe(domain) as probe:
            watch = TwinWatch(probe)
            encoder = probe.collect("/valve/joint_states", JointState, qos_profile_sensor_data)
            truth = probe.collect("/twin/joint_states", JointState, qos_profile_sensor_data)
            torque = probe.collect("/hand/torque_enabled", Bool, LATCHED)
            wait_until(lambda: watch.torques((*HAND_IDS, WINCH_ID), True), 180,
                       what="the hand driver and the crane switching their servos on")
            wait_until(lambda: torque and torque[-1].data, 30, what="/hand/torque_enabled")
            commands = probe.publisher("/hand/command", JointState, 1)
            # the scripted valve policy: the power pair's grasp-twist-release gait, 5 Hz
            start = len(truth)
            for _ in range(10):
                for twist, pair in ((-0.5, 0.0), (-0.5, 1.5), (0.5, 1.5), (0.5, 0.0)):
                    commands.publish(JointState(name=list(MOTOR_NAMES),
                                                position=[twist, pair, 0.0, 0.0]))
                    pace(0.2)
            wait_until(lambda: len(truth) > start + 10, 30, what="ground truth")
            window = truth[start:]
            assert_encoder_follows_the_twin(encoder, window, moved=1.0)

            # an injected overload: the driver's load protection, then the servo's own error
            faults = probe.publisher("/twin/fault", String)
            faults.publish(String(data="{servo: 11, load: -3.0}"))
            wait_until(lambda: int(watch.status.get("hand_driver/finger", {}).get(
                "load_retargets", 0)) >= 1, 60, what="the driver re-targeting the finger")
            wait_until(lambda: "overload" in watch.status["hand_driver/finger"]["message"], 60,
                       what="the finger's overload error in the driver's diagnostics")
            wait_until(lambda: watch.torque(11) is False, 30, what="the finger's torque off")
            assert watch.torques((10, 12, 13), True)
            faults.publish(String(data="{clear: true}"))
            reply = probe.call(Trigger, "/hand/reboot", Trigger.Request(), timeout=30)
            assert reply.success, reply.message
            wait_until(lambda: watch.status["hand_driver/finger"]["message"] == "ok"
                       and watch.torque(11), 30, what="the finger rebooted and re-engaged")

            # the e-stop: every actuator's servo off at once; enabling refused until released
            estop = probe.publisher("/estop", Bool, LATCHED, subscribers=2)  # driver, crane
            estop.publish(Bool(data=True))
            wait_until(lambda: watch.torques((*HAND_IDS, WINCH_ID), False), 30,
                       what="torque off on the hand and the winch")
            wait_until(lambda: not torque[-1].data, 30, what="/hand/torque_enabled false")
            enable = SetBool.Request(data=True)
            assert not probe.call(SetBool, "/hand/enable", enable, timeout=30).success
            estop.publish(Bool(data=False))
            wait_until(lambda: watch.status["hand_driver"]["estop"] == "False", 30,
                       what="the e-stop released")
            assert watch.torques(HAND_IDS, False)  # releasing switches nothing on
            assert probe.call(SetBool, "/hand/enable", enable, timeout=30).success
            wait_until(lambda: watch.torques(HAND_IDS, True), 30, what="the hand re-enabled")
        # SIGINT: the drivers switch their servos off before the twin goes
        graph.send_signal(signal.SIGINT)
        assert graph.wait(120) == 0, (tmp_path / "bringup.out").read_text()[-6000:]
    finally:
        if graph.poll() is None:
            graph.kill()
            graph.wait(30)
        out.close()
    exits = torque_at_exit(run)
    assert exits == {i: False for i in (1, *HAND_IDS, WINCH_ID)}, exits


# ---- the whole profile on gaiting ---------------------------------------------------------
@pytest.fixture(scope="module")
def gaiting_run(tmp_path_factory) -> tuple[Path, str]:
    run = tmp_path_factory.mktemp("twin_gaiting") / "run"
    return run, bringup(run, SHORT + GAITING).stdout


def test_a_dropped_apple_is_detected_and_the_crane_brings_it_back(gaiting_run):
    run, _ = gaiting_run
    log = read_run(run, ("/crane/state", "/mopac/episode", "/mopac/transition", "/object/pose",
                         "/sim/object_pose"))
    # every episode after a completed crane reset starts with the apple hanging on the tether
    # below the open hand (the crane does not close the hand) and ends at once as a drop;
    # resets may fail when the loaded machine starves the twin's bus threads (winch timeouts)
    episodes = [{kv.key: kv.value for kv in m.values} for _, m in log["/mopac/episode"]]
    reset = [e for e in episodes if not e["end_reason"].startswith("reset failed")]
    assert reset and all(e["end_reason"].startswith("drop") for e in reset), episodes
    failed = {e["end_reason"] for e in episodes} - {e["end_reason"] for e in reset}
    assert all(re.search(r"winch fault: servo 20: (timeout|missing)", r) for r in failed), failed
    # the crane node's whole sequence, through the twin's winch
    crane = [(t, m.data) for t, m in log["/crane/state"]]
    states = [s for _, s in crane]
    cycle = ["lifting", "holding", "lowering", "releasing", "idle"]
    starts = [i for i in range(len(states)) if states[i:i + 5] == cycle]
    assert len(starts) >= len(reset), states
    # ... which draws the apple back to the palm: the twin's ground truth while it holds
    truth = [(t, m.pose.position.z) for t, m in log["/sim/object_pose"]]
    nominal = GaitingTask().nominal_position[2]
    for i in starts:
        held = [z for t, z in truth if crane[i + 1][0] <= t <= crane[i + 2][0]]
        assert held and max(held) == pytest.approx(nominal, abs=0.015), (held[:3], nominal)
    # the tracker's pose is the object part of the gaiting observation
    task = GaitingTask()
    tracked = np.array([[m.pose.position.x, m.pose.position.y, m.pose.position.z]
                        for _, m in log["/object/pose"]])
    transitions = [segments.from_msg(m, segments.TRANSITION) for _, m in log["/mopac/transition"]]
    visible = [t for t in transitions if t["next_obs"][-1] == 1.0]
    assert transitions and len(tracked) > 10
    for t in visible:
        position = task.nominal_position + task.position_scale * t["next_obs"][12:15]
        assert np.min(np.linalg.norm(tracked - position, axis=1)) < 1e-9
