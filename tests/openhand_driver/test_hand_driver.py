"""The hand_driver node over real DDS, driving the emulated bus of this test process."""

from __future__ import annotations

import itertools
import math
import signal
import statistics
import time

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool
from std_srvs.srv import SetBool, Trigger

from openhand_driver import control_table as ct
from openhand_driver.motors import JOINT_NAMES, default_hand
from ros_support.topics import COMMAND_QOS, LATCHED_QOS
from tests.openhand_driver.emulation import LATENCY_MS, median_lag_to_next_read, record_sync_reads
from tests.ros_helpers import NodeProcess, RosProbe, seconds, wait_until

MOTORS = {m.name: m for m in default_hand()}
ID = {m.name: m.servo_id for m in default_hand()}


def driver(domain: int, port: str, **params) -> NodeProcess:
    return NodeProcess("openhand_driver.hand_driver", domain,
                       {"port": port, "rate": 50.0, "command_timeout": 30.0,
                        "latency_timer": LATENCY_MS, **params})


def call(probe: RosProbe, srv_type: type, name: str, request, tries: int = 3):
    """A service call retried with a new client when no reply comes (on a loaded machine a
    request of a just-created client can be lost in discovery). Only for idempotent calls."""
    for attempt in range(tries):
        try:
            return probe.call(srv_type, name, request, timeout=20)
        except TimeoutError:
            if attempt == tries - 1:
                raise
    return None


def latest_status(diagnostics: list, name: str):
    for msg in reversed(diagnostics):
        for status in msg.status:
            if status.name == name:
                return status
    return None


def status_message(diagnostics: list, name: str) -> str:
    status = latest_status(diagnostics, name)
    return status.message if status else ""


def status_value(diagnostics: list, name: str, key: str) -> str | None:
    status = latest_status(diagnostics, name)
    values = {kv.key: kv.value for kv in status.values} if status else {}
    return values.get(key)


def torque(emulator) -> dict[str, bool]:
    return {n: emulator.servo(i).torque_on for n, i in ID.items()}


def test_commands_move_the_motors_and_states_arrive_at_the_rate(ros_domain_id, emulator):
    with RosProbe(ros_domain_id) as probe, driver(ros_domain_id, emulator.path):
        states = probe.collect("/hand/joint_states", JointState, qos_profile_sensor_data)
        wait_until(lambda: len(states) >= 5, 60, what="joint states")
        assert list(states[-1].name) == list(JOINT_NAMES)
        command = probe.publisher("/hand/command", JointState, COMMAND_QOS)
        goals = [0.5, 2.0, 1.0, 1.5]
        command.publish(JointState(name=list(JOINT_NAMES), position=goals))
        counts = {n: MOTORS[n].to_counts(g) for n, g in zip(JOINT_NAMES, goals, strict=True)}
        wait_until(lambda: all(emulator.register(ID[n], ct.GOAL_POSITION) == c
                               for n, c in counts.items()), 30, what="goals on the bus")
        wait_until(lambda: all(abs(p - g) < 0.01 for p, g in
                               zip(states[-1].position, goals, strict=True)), 30,
                   what="joint states at the goals")
        first = len(states)
        wait_until(lambda: len(states) >= first + 100, 60, what="100 more joint states")
        stamps = [seconds(s.header.stamp) for s in states[first:first + 101]]
        # The timer's period is the median interval; the mean also carries the stalls a loaded
        # machine imposes on every process, so it gets a looser bound.
        period = statistics.median(b - a for a, b in itertools.pairwise(stamps))
        assert 0.8 / 50 <= period <= 1.25 / 50, f"median interval {1e3 * period:.1f} ms"
        rate = 100 / (stamps[-1] - stamps[0])
        assert 0.5 * 50 <= rate <= 1.1 * 50, f"{rate:.1f} Hz"


def test_joint_states_are_stamped_when_they_are_asked_for(ros_domain_id, emulator):
    """With servos that answer 1 ms late, the stamp is the time of the request, just before the
    cycle's SYNC_READ reaches the bus; not of the answers, or of the goal writes after them
    (~14 ms before the next read at 50 Hz)."""
    reads = record_sync_reads(emulator)
    with emulator.lock:
        for servo_id in ID.values():
            emulator.servo(servo_id).faults.reply_delay = 0.001
    with RosProbe(ros_domain_id) as probe, driver(ros_domain_id, emulator.path):
        states = probe.collect("/hand/joint_states", JointState, qos_profile_sensor_data)
        wait_until(lambda: len(states) >= 100, 90, what="100 joint states")
    stamps = [seconds(s.header.stamp) for s in states]
    lag = median_lag_to_next_read(stamps, list(reads))
    assert lag < 0.005, f"{1e3 * lag:.1f} ms from a stamp to its read"


def test_bad_commands_never_reach_the_bus(ros_domain_id, emulator):
    with RosProbe(ros_domain_id) as probe, driver(ros_domain_id, emulator.path) as node:
        diagnostics = probe.collect("/diagnostics", DiagnosticArray)
        command = probe.publisher("/hand/command", JointState, COMMAND_QOS)
        bad = [
            JointState(name=["twist", "pair"], position=[0.5, math.nan]),
            JointState(name=["thumb"], position=[math.inf]),
            JointState(name=["twist", "pair"], position=[0.5]),  # malformed
            JointState(name=["wrist"], position=[0.0]),
            JointState(),  # no names: must not count as a command for the watchdog
        ]
        for n, msg in enumerate(bad, 1):
            command.publish(msg)
            wait_until(lambda n=n: status_value(diagnostics, "hand_driver",
                                                "rejected_commands") == str(n),
                       30, what=f"rejection {n} in /diagnostics")
        command.publish(JointState(name=["twist", "thumb"], position=[100.0, -100.0]))
        low_thumb = MOTORS["thumb"].count_limits()[0]
        high_twist = MOTORS["twist"].count_limits()[1]
        wait_until(lambda: emulator.register(ID["twist"], ct.GOAL_POSITION) == high_twist and
                   emulator.register(ID["thumb"], ct.GOAL_POSITION) == low_thumb, 30,
                   what="clipped goals")
        assert node.alive()
        for name in JOINT_NAMES:
            low, high = MOTORS[name].count_limits()
            history = emulator.servo(ID[name]).goal_history
            assert history and all(low <= g <= high for g in history), name
        assert "non-finite" in node.output() and "unknown joint" in node.output()


@pytest.mark.parametrize("action", ["hold", "torque_off"])
def test_command_watchdog(ros_domain_id, emulator, action):
    params = {"command_timeout": 0.5, "timeout_action": action}
    with RosProbe(ros_domain_id) as probe, driver(ros_domain_id, emulator.path, **params):
        diagnostics = probe.collect("/diagnostics", DiagnosticArray)
        torque_state = probe.collect("/hand/torque_enabled", Bool, LATCHED_QOS)
        wait_until(lambda: torque_state and torque_state[-1].data, 60, what="torque on")
        command = probe.publisher("/hand/command", JointState, COMMAND_QOS)
        command.publish(JointState(name=["twist"], position=[0.8]))
        wait_until(lambda: status_value(diagnostics, "hand_driver", "command_timeout") == "True",
                   30, what="the command timeout in /diagnostics")
        if action == "hold":
            assert all(torque(emulator).values())
            wait_until(lambda: abs(emulator.register(ID["twist"], ct.GOAL_POSITION)
                                   - emulator.register(ID["twist"], ct.PRESENT_POSITION)) <= 2,
                       30, what="goal = present position")
        else:
            wait_until(lambda: not any(torque(emulator).values()), 30, what="torque off")
            wait_until(lambda: not torque_state[-1].data, 30,
                       what="torque off on /hand/torque_enabled")


def test_estop_turns_torque_off_and_sigterm_leaves_the_hand_safe(ros_domain_id, emulator):
    """/hand/torque_enabled (latched) follows the e-stop and /hand/enable; releasing the e-stop
    leaves torque off until the operator's /hand/enable."""
    with RosProbe(ros_domain_id) as probe, driver(ros_domain_id, emulator.path) as node:
        states = probe.collect("/hand/joint_states", JointState, qos_profile_sensor_data)
        wait_until(lambda: states and all(torque(emulator).values()), 60,
                   what="the driver up with torque on")
        torque_state = probe.collect("/hand/torque_enabled", Bool, LATCHED_QOS)
        wait_until(lambda: torque_state, 30, what="the latched torque state")
        assert [m.data for m in torque_state] == [True]
        estop = probe.publisher("/estop", Bool, LATCHED_QOS)
        estop.publish(Bool(data=True))
        wait_until(lambda: not any(torque(emulator).values()), 30, what="e-stop torque off")
        wait_until(lambda: len(torque_state) == 2, 30, what="torque off on the topic")
        refused = call(probe, SetBool, "/hand/enable", SetBool.Request(data=True))
        assert not refused.success and "e-stop" in refused.message
        assert not any(torque(emulator).values())
        diagnostics = probe.collect("/diagnostics", DiagnosticArray)
        estop.publish(Bool(data=False))
        wait_until(lambda: status_value(diagnostics, "hand_driver", "estop") == "False", 30,
                   what="the release in /diagnostics")  # the request must not overtake it
        seen = len(diagnostics)  # cycles go on after the release: torque stays off
        wait_until(lambda: len(diagnostics) >= seen + 3, 30, what="more diagnostics")
        assert status_value(diagnostics, "hand_driver", "enabled") == "False"
        assert not any(torque(emulator).values())
        assert [m.data for m in torque_state] == [True, False]
        reply = call(probe, SetBool, "/hand/enable", SetBool.Request(data=True))
        assert reply.success, reply.message
        assert all(torque(emulator).values())
        # published before the reply; it may still be on its way
        wait_until(lambda: len(torque_state) == 3, 30, what="torque on on the topic")
        assert [m.data for m in torque_state] == [True, False, True]
        assert node.stop(signal.SIGTERM) == 0
        assert not any(torque(emulator).values())


def test_a_burst_of_sigterms_still_leaves_every_servo_torque_off(ros_domain_id, emulator):
    """A SIGKILLed multi-threaded supervisor sends its parent-death SIGTERM once per thread the
    node is reparented through: the later ones must not cut the torque-off short (they did,
    leaving 3 of 4 servos powered)."""
    with RosProbe(ros_domain_id) as probe, driver(ros_domain_id, emulator.path) as node:
        states = probe.collect("/hand/joint_states", JointState, qos_profile_sensor_data)
        wait_until(lambda: len(states) > 10 and all(torque(emulator).values()), 60,
                   what="the driver up with torque on")
        for _ in range(200):  # over the ~10 ms the driver takes to switch the servos off
            if node.proc.poll() is not None:
                break
            node.proc.send_signal(signal.SIGTERM)
            time.sleep(0.0002)
        assert node.proc.wait(30) == 0, node.output()
        assert not any(torque(emulator).values()), torque(emulator)


def test_overload_is_reported_torque_goes_off_and_reboot_restores(ros_domain_id, emulator):
    with RosProbe(ros_domain_id) as probe, driver(ros_domain_id, emulator.path):
        diagnostics = probe.collect("/diagnostics", DiagnosticArray)
        wait_until(lambda: latest_status(diagnostics, "hand_driver/finger"), 60,
                   what="diagnostics")
        emulator.latch_error(ID["finger"], ct.HW_OVERLOAD)
        wait_until(lambda: "overload" in status_message(diagnostics, "hand_driver/finger"), 30,
                   what="overload in /diagnostics")
        assert latest_status(diagnostics, "hand_driver/finger").level == bytes([2])
        assert not emulator.servo(ID["finger"]).torque_on
        reply = call(probe, Trigger, "/hand/reboot", Trigger.Request())
        assert reply.success and "finger" in reply.message
        assert all(torque(emulator).values())
        assert emulator.servo(ID["finger"]).hardware_error == 0
        wait_until(lambda: latest_status(diagnostics, "hand_driver/finger").level == bytes([0]),
                   30, what="finger OK again")


def test_vanished_servo_is_reported_and_the_others_keep_serving(ros_domain_id, emulator):
    with RosProbe(ros_domain_id) as probe, driver(ros_domain_id, emulator.path):
        states = probe.collect("/hand/joint_states", JointState, qos_profile_sensor_data)
        diagnostics = probe.collect("/diagnostics", DiagnosticArray)
        wait_until(lambda: states, 60, what="joint states")
        emulator.servo(ID["pair"]).faults.vanished = True
        wait_until(lambda: "missing" in status_message(diagnostics, "hand_driver/pair"), 30,
                   what="pair missing in /diagnostics")
        wait_until(lambda: list(states[-1].name) == ["twist", "finger", "thumb"], 30,
                   what="joint states of the other three")
        command = probe.publisher("/hand/command", JointState, COMMAND_QOS)
        command.publish(JointState(name=["twist", "pair"], position=[0.7, 1.5]))
        target = MOTORS["twist"].to_counts(0.7)
        wait_until(lambda: emulator.register(ID["twist"], ct.GOAL_POSITION) == target, 30,
                   what="twist still commanded")
        emulator.servo(ID["pair"]).faults.vanished = False
        wait_until(lambda: list(states[-1].name) == list(JOINT_NAMES), 30, what="pair back")
        for sid in ID.values():  # the whole bus goes quiet: no joint states, not empty ones
            emulator.servo(sid).faults.vanished = True
        wait_until(lambda: all("missing" in status_message(diagnostics, f"hand_driver/{n}")
                               for n in JOINT_NAMES), 30, what="every joint missing")
        seen = len(diagnostics)
        wait_until(lambda: len(diagnostics) >= seen + 3, 30, what="a second of silence")
        assert all(s.name for s in states)
        for sid in ID.values():
            emulator.servo(sid).faults.vanished = False
        wait_until(lambda: list(states[-1].name) == list(JOINT_NAMES), 30, what="all back")


def test_port_emulated_runs_the_bus_in_process(ros_domain_id):
    with RosProbe(ros_domain_id) as probe, driver(ros_domain_id, "emulated"):
        states = probe.collect("/hand/joint_states", JointState, qos_profile_sensor_data)
        wait_until(lambda: states, 60, what="joint states")
        assert list(states[-1].name) == list(JOINT_NAMES)
        assert call(probe, SetBool, "/hand/enable", SetBool.Request(data=False)).success


@pytest.mark.parametrize("port, params, reason", [
    ("/nonexistent/ttyUSB9", {}, "cannot open"),
    ("emulated", {"twist.id": 1.5}, "expecting type 'INTEGER'"),
    ("emulated", {"timeout_action": "explode"}, "timeout_action must be"),
    ("emulated", {"rate": 20.0}, "at least 50 Hz"),
])
def test_a_bad_port_or_parameter_is_a_clear_error(ros_domain_id, port, params, reason):
    node = driver(ros_domain_id, port, **params)
    wait_until(lambda: not node.alive(), 60, what="the driver to exit")
    assert node.stop() == 1
    assert reason in node.output() and "Traceback" not in node.output()
