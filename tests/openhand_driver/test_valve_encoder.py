"""The valve_encoder node over real DDS, reading an emulated valve servo turned from outside."""

from __future__ import annotations

import math
import time

import pytest
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from openhand_driver.emulated_bus import EmulatedBus
from openhand_driver.motors import COUNTS_PER_REV, RAD_PER_COUNT
from tests.openhand_driver.emulation import LATENCY_MS, median_lag_to_next_read, record_sync_reads
from tests.ros_helpers import NodeProcess, RosProbe, seconds, wait_until


@pytest.fixture
def valve():
    with EmulatedBus([1]) as bus:
        yield bus


def true_position(valve) -> float:
    with valve.lock:
        servo = valve.servo(1)
        servo.advance(time.monotonic())
        return servo.position


def test_unwrapped_angle_over_several_turns_both_ways_and_home(ros_domain_id, valve):
    params = {"port": valve.path, "rate": 50.0, "home_angle": 0.5, "latency_timer": LATENCY_MS}
    with RosProbe(ros_domain_id) as probe, \
            NodeProcess("openhand_driver.valve_encoder", ros_domain_id, params):
        states = probe.collect("/valve/joint_states", JointState, qos_profile_sensor_data)
        wait_until(lambda: states, 60, what="valve joint states")
        assert list(states[-1].name) == ["valve"]
        start_angle, start_counts = states[-1].position[0], true_position(valve)
        for turns_per_s, turns in ((2.0, 3.0), (-3.0, -5.0)):
            with valve.lock:
                valve.servo(1).external_velocity = turns_per_s * COUNTS_PER_REV
            goal = true_position(valve) + turns * COUNTS_PER_REV
            wait_until(lambda g=goal, v=turns_per_s: (true_position(valve) - g) * v >= 0, 60,
                       what=f"{turns} turns")
            with valve.lock:
                valve.servo(1).external_velocity = 0.0
            stopped = true_position(valve)
            expected = start_angle + (stopped - start_counts) * RAD_PER_COUNT

            def caught_up(e=expected):
                return states and abs(states[-1].position[0] - e) < 0.01

            wait_until(caught_up, 30, what="the published angle to match the shaft")
        # Net -2 turns give or take the overshoots of stopping the shaft (load-dependent).
        assert states[-1].position[0] - start_angle < -1.5 * 2 * math.pi
        assert all(math.isfinite(s.velocity[0]) for s in states)
        assert min(s.velocity[0] for s in states) < -2 * 2 * math.pi * 0.8
        reply = probe.call(Trigger, "/valve/home", Trigger.Request(), timeout=60)
        assert reply.success, reply.message
        wait_until(lambda: abs(states[-1].position[0] - 0.5) < 0.05, 30, what="the home angle")
        assert not valve.servo(1).torque_on


def test_an_angle_is_stamped_when_it_is_asked_for(ros_domain_id, valve):
    """With a servo that answers 30 ms late, the stamp is the time of the request (just before
    the SYNC_READ reaches the bus), not of the answer (~170 ms before the next one at 5 Hz)."""
    reads = record_sync_reads(valve)
    with valve.lock:
        valve.servo(1).faults.reply_delay = 0.03
    params = {"port": valve.path, "rate": 5.0, "home_service": False, "latency_timer": LATENCY_MS}
    with RosProbe(ros_domain_id) as probe, \
            NodeProcess("openhand_driver.valve_encoder", ros_domain_id, params):
        states = probe.collect("/valve/joint_states", JointState, qos_profile_sensor_data)
        wait_until(lambda: len(states) >= 15, 90, what="15 valve joint states")
    stamps = [seconds(s.header.stamp) for s in states]
    lag = median_lag_to_next_read(stamps, list(reads))
    assert lag < 0.015, f"{1e3 * lag:.1f} ms from a stamp to its read"
