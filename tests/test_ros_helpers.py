"""The integration helpers work over real DDS between two processes."""

from std_msgs.msg import String

from tests.ros_helpers import NodeProcess, RosProbe, wait_until

TALKER = """
import rclpy
from std_msgs.msg import String
rclpy.init()
node = rclpy.create_node('talker')
pub = node.create_publisher(String, '/chatter', 10)
node.create_timer(0.05, lambda: pub.publish(String(data='hello')))
try:
    rclpy.spin(node)
except KeyboardInterrupt:
    pass
"""


def test_probe_hears_a_node_process(ros_domain_id, tmp_path):
    script = tmp_path / "talker.py"
    script.write_text(TALKER)
    with RosProbe(ros_domain_id) as probe:
        heard = probe.collect("/chatter", String)
        with NodeProcess(str(script), ros_domain_id) as talker:
            wait_until(lambda: len(heard) >= 3, 60, what="three messages on /chatter")
            assert talker.alive()
        assert heard[0].data == "hello"
    assert not talker.alive() and not talker.log_path.exists()  # stopped, its log file removed


def test_a_stopped_process_keeps_its_output_and_removes_its_log(ros_domain_id, tmp_path):
    script = tmp_path / "hello.py"
    script.write_text("print('hello from the node', flush=True)\n")
    with NodeProcess(str(script), ros_domain_id) as proc:
        wait_until(lambda: not proc.alive(), 60, what="the script to print and exit")
        log = proc.log_path
    assert not log.exists()
    assert "hello from the node" in proc.output()
    assert proc.stop() == 0  # a second stop keeps the code and the text
    assert "hello from the node" in proc.output()
