"""What a graph exposes: with LOCALHOST every UDP socket of its nodes is bound to 127.0.0.1 (the
Fast DDS profile bringup gives them) and topics still flow; the domain is explicit, printed, and a
graph refuses to start on a domain where another one's env node or hand driver runs."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from bringup.profiles import load_profile
from bringup.supervisor import LOCALHOST_PROFILE, Supervisor
from tests.bringup.conftest import GRAPH, ROOT
from tests.ros_helpers import NodeProcess, ros_env

HEARD = "[controller] [INFO]"


def udp_sockets(pid: int) -> list[str]:
    """Local addresses (`ip:port`) of the UDP (v4 and v6) sockets process `pid` has open."""
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        try:
            target = os.readlink(fd)
        except FileNotFoundError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    found = []
    for table in ("/proc/net/udp", "/proc/net/udp6"):
        for line in Path(table).read_text().splitlines()[1:]:
            fields = line.split()
            if fields[9] in inodes:
                address, port = fields[1].split(":")
                ip = (".".join(str(int(address[i:i + 2], 16)) for i in (6, 4, 2, 0))
                      if len(address) == 8 else f"[{address}]")
                found.append(f"{ip}:{int(port, 16)}")
    return found


def test_localhost_graph_listens_only_on_loopback_and_topics_flow(bringup):
    b = bringup()
    b.wait_for(HEARD)  # the controller hears the hand: topics flow
    sockets = {pid: udp_sockets(pid) for pid in b.started_pids()}
    assert all(sockets.values()), sockets  # every node has its DDS sockets
    outside = {pid: [s for s in found if not s.startswith("127.0.0.1:")]
               for pid, found in sockets.items()}
    assert not any(outside.values()), outside
    assert udp_sockets(b.proc.pid) == []  # the supervisor itself is no DDS participant
    assert f"transport: UDP on 127.0.0.1 and shared memory only ({LOCALHOST_PROFILE})" \
        in b.output()


def test_domain_with_a_hand_driver_on_it_is_refused(bringup, ros_domain_id):
    other = NodeProcess("tests.bringup.graph_node", ros_domain_id,
                        env=ros_env(ros_domain_id, PYTHONPATH=str(ROOT),
                                    BRINGUP_TEST_NODE="hand_driver"))
    with other:
        b = bringup()
        assert b.wait_exit(120) == 2, b.output()
    assert f"ROS domain {ros_domain_id} already has hand_driver: another graph runs there" \
        in b.output()
    assert b.started_pids() == []


def test_domain_is_explicit_and_printed(bringup, ros_domain_id, tmp_path, monkeypatch):
    b = bringup()
    b.wait_for(HEARD)
    assert f"ROS_DOMAIN_ID {ros_domain_id} (the environment's ROS_DOMAIN_ID)" in b.output()
    monkeypatch.delenv("ROS_DOMAIN_ID")
    p = load_profile(GRAPH, run_dir=str(tmp_path))
    assert Supervisor(p).domain() == (0, "ROS's default: neither the profile nor ROS_DOMAIN_ID "
                                         "sets one")
    assert Supervisor(p).environment(p.node("hand"))["ROS_DOMAIN_ID"] == "0"
    monkeypatch.setenv("ROS_DOMAIN_ID", "x1")
    with pytest.raises(ValueError, match=r"ROS_DOMAIN_ID='x1' of the environment is not 0\.\.232"):
        Supervisor(p).domain()
    result = subprocess.run([sys.executable, "-m", "bringup", "--config", str(GRAPH), "--domain",
                             "77", "--dry-run", "--run-dir", str(tmp_path / "run")],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    snapshot = yaml.safe_load((tmp_path / "run" / "params" / "profile.yaml").read_text())
    assert snapshot["ros_domain_id"] == 77


def test_profiles_file_of_the_user_is_kept_and_subnet_warns(tmp_path, monkeypatch):
    monkeypatch.delenv("FASTRTPS_DEFAULT_PROFILES_FILE", raising=False)
    monkeypatch.delenv("FASTDDS_DEFAULT_PROFILES_FILE", raising=False)
    p = load_profile(GRAPH, run_dir=str(tmp_path))
    env = Supervisor(p).environment(p.node("hand"))
    assert env["FASTRTPS_DEFAULT_PROFILES_FILE"] == env["FASTDDS_DEFAULT_PROFILES_FILE"] \
        == str(LOCALHOST_PROFILE)
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SYSTEM_DEFAULT"  # the file decides
    monkeypatch.setenv("FASTRTPS_DEFAULT_PROFILES_FILE", "/mine.xml")
    env = Supervisor(p).environment(p.node("hand"))
    assert env["FASTRTPS_DEFAULT_PROFILES_FILE"] == "/mine.xml"
    assert "FASTDDS_DEFAULT_PROFILES_FILE" not in env
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert "/mine.xml (yours)" in Supervisor(p).network_notes()[0]
    subnet = load_profile(GRAPH, ["discovery_range=SUBNET"], run_dir=str(tmp_path))
    env = Supervisor(subnet).environment(subnet.node("hand"))
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SUBNET"
    assert Supervisor(subnet).network_notes()[0].startswith(
        "WARNING: discovery SUBNET: DDS here has no authentication or encryption")
