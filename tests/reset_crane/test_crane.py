"""The reset_crane node over real DDS, winding the emulated winch of this test process."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

from diagnostic_msgs.msg import DiagnosticArray
from std_msgs.msg import Bool, String
from std_srvs.srv import Trigger

from openhand_driver import control_table as ct
from openhand_driver.motors import RAD_PER_COUNT
from ros_support.topics import LATCHED_HISTORY_QOS, LATCHED_QOS
from tests.openhand_driver.emulation import LATENCY_MS
from tests.reset_crane.conftest import FAST, WINCH_ID
from tests.ros_helpers import NodeProcess, RosProbe, wait_until

SPOOL = 0.015


def crane(domain: int, port: str) -> NodeProcess:
    return NodeProcess("reset_crane.crane", domain,
                       {"port": port, "winch.servo_id": WINCH_ID, "winch.spool_radius": SPOOL,
                        "latency_timer": LATENCY_MS, **FAST})


def wound(counts: int, rest: int) -> float:
    return (counts - rest) * RAD_PER_COUNT * SPOOL


def test_reset_runs_the_phases_and_the_node_survives_faults(ros_domain_id, winch_bus):
    servo = winch_bus.servo(WINCH_ID)
    with RosProbe(ros_domain_id) as probe, crane(ros_domain_id, winch_bus.path) as node:
        states = probe.collect("/crane/state", String, LATCHED_HISTORY_QOS)
        diagnostics = probe.collect("/diagnostics", DiagnosticArray)
        wait_until(lambda: states and servo.torque_on, 60, what="the crane up, winch engaged")
        rest = servo.get(ct.PRESENT_POSITION)

        reply = probe.call(Trigger, "/crane/reset", Trigger.Request(), timeout=60)
        assert reply.success, reply.message
        reports_before = len(diagnostics)
        wait_until(lambda: states[-1].data == "idle" and len(states) >= 6, 30,
                   what="the final idle state")
        assert [s.data for s in states] == ["idle", "lifting", "holding", "lowering",
                                            "releasing", "idle"]
        goals = [wound(g, rest) for g in servo.goal_history]
        assert abs(max(goals) - FAST["palm_wound"]) < 0.004
        assert abs(goals[-1]) < 0.004  # paid out to slack again

        def wound_reported():
            for msg in diagnostics[reports_before:]:  # reports since the reset
                for status in msg.status:
                    values = {kv.key: kv.value for kv in status.values}
                    if status.name == "reset_crane" and values.get("phase") == "idle":
                        return abs(float(values["wound_m"])) < 0.004
            return False
        wait_until(wound_reported, 30, what="the slack tether in /diagnostics")

        with winch_bus.lock:  # the tether snags 5 mm up
            servo.obstacle = rest + round(0.005 / (RAD_PER_COUNT * SPOOL))
        reply = probe.call(Trigger, "/crane/reset", Trigger.Request(), timeout=60)
        assert not reply.success and "stall" in reply.message
        wait_until(lambda: states[-1].data == "fault", 30, what="the fault state")
        def stall_diagnosed():
            return diagnostics and any(
                s.name == "reset_crane" and s.level == bytes([2]) and "stall" in s.message
                for s in diagnostics[-1].status)
        wait_until(stall_diagnosed, 30, what="the stall in /diagnostics")

        with winch_bus.lock:
            servo.obstacle = None
        with ThreadPoolExecutor(2) as pool:  # two requests at once: one runs, one is refused
            first = pool.submit(probe.call, Trigger, "/crane/reset", Trigger.Request(), 60)
            wait_until(lambda: states[-1].data == "lifting", 30, what="lifting")
            second = probe.call(Trigger, "/crane/reset", Trigger.Request(), timeout=60)
            assert not second.success and "already running" in second.message
            assert first.result().success, first.result().message

        winch_bus.latch_error(WINCH_ID, ct.HW_OVERLOAD)
        reply = probe.call(Trigger, "/crane/reset", Trigger.Request(), timeout=60)
        assert not reply.success and "overload" in reply.message
        assert node.alive()


def test_estop_mid_lift_releases_the_winch_and_fails_the_reset(ros_domain_id, winch_bus):
    servo = winch_bus.servo(WINCH_ID)
    with RosProbe(ros_domain_id) as probe, crane(ros_domain_id, winch_bus.path) as node:
        states = probe.collect("/crane/state", String, LATCHED_HISTORY_QOS)
        estop = probe.publisher("/estop", Bool, LATCHED_QOS)
        wait_until(lambda: states and servo.torque_on, 60, what="the crane up")
        with ThreadPoolExecutor(1) as pool:
            reset = pool.submit(probe.call, Trigger, "/crane/reset", Trigger.Request(), 60)
            wait_until(lambda: states[-1].data == "lifting", 30, what="lifting")
            estop.publish(Bool(data=True))
            reply = reset.result()
        assert not reply.success and "e-stop" in reply.message
        assert not servo.torque_on
        refused = probe.call(Trigger, "/crane/reset", Trigger.Request())
        assert not refused.success and "e-stop" in refused.message
        estop.publish(Bool(data=False))
        wait_until(lambda: "e-stop released" in node.output(), 30, what="the release")
        reply = probe.call(Trigger, "/crane/reset", Trigger.Request(), timeout=60)
        assert reply.success, reply.message
        assert servo.torque_on  # holding the tether at rest
        assert node.stop() == 0
        assert not servo.torque_on  # torque off on shutdown
