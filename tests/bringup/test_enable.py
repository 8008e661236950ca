"""`python -m bringup enable [--off]` against a /hand/enable server of this test over real DDS."""

from __future__ import annotations

import subprocess
import sys

import pytest
from std_srvs.srv import SetBool

from tests.ros_helpers import RosProbe, ros_env


def run(domain: int, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "bringup", "enable", *args],
                          env=ros_env(domain), capture_output=True, text=True, timeout=120)


@pytest.fixture
def hand(ros_domain_id):
    """A /hand/enable server that refuses torque on while `refuse` holds a reason."""
    with RosProbe(ros_domain_id, "enable_test_hand") as probe:
        state = {"requests": [], "refuse": ""}

        def on_enable(request, response):
            state["requests"].append(request.data)
            if request.data and state["refuse"]:
                response.success, response.message = False, state["refuse"]
            else:
                response.success = True
                response.message = "torque on" if request.data else "torque off"
            return response

        probe.node.create_service(SetBool, "/hand/enable", on_enable)
        yield state


def test_enable_and_off_call_the_service_and_print_its_reply(hand, ros_domain_id):
    result = run(ros_domain_id)
    assert result.returncode == 0, result.stderr
    assert result.stdout == "/hand/enable true: torque on\n"
    result = run(ros_domain_id, "--off")
    assert result.returncode == 0, result.stderr
    assert result.stdout == "/hand/enable false: torque off\n"
    assert hand["requests"][0] is True and hand["requests"][-1] is False


def test_a_refusal_is_an_error(hand, ros_domain_id):
    hand["refuse"] = "e-stop is active"
    result = run(ros_domain_id)
    assert result.returncode == 1 and result.stdout == ""
    assert "/hand/enable true failed: e-stop is active" in result.stderr


def test_no_service_in_the_domain_gives_up_at_the_deadline(ros_domain_id):
    result = run(ros_domain_id, "--timeout", "1")
    assert result.returncode == 1
    assert "no /hand/enable within 1 s" in result.stderr
    assert f"ROS_DOMAIN_ID={ros_domain_id}" in result.stderr
