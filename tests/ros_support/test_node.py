"""`call_service` over real DDS: a restarted server answers although the killed one's endpoints
still linger in discovery."""

import signal

from std_srvs.srv import Trigger

from tests.ros_helpers import NodeProcess, RosProbe

SERVER = """
import sys
import rclpy
from std_srvs.srv import Trigger

def answer(request, response):
    response.success, response.message = True, sys.argv[1]
    return response

rclpy.init()
node = rclpy.create_node('server')
node.create_service(Trigger, '/who', answer)
try:
    rclpy.spin(node)
except KeyboardInterrupt:
    pass
"""


def test_resent_request_reaches_the_restarted_server(ros_domain_id, tmp_path):
    script = tmp_path / "server.py"
    script.write_text(SERVER)
    with RosProbe(ros_domain_id) as probe:
        with NodeProcess(str(script), ros_domain_id, args=["first"]) as first:
            assert probe.call(Trigger, "/who", Trigger.Request(), 60).message == "first"
            first.stop(signal.SIGKILL)
        with NodeProcess(str(script), ros_domain_id, args=["second"]):
            # each call is a fresh client, matched at once to the dead server's endpoints
            replies = [probe.call(Trigger, "/who", Trigger.Request(), 60, resend_after=2)
                       for _ in range(3)]
    assert [r.message for r in replies] == ["second"] * 3
