"""Profile loading, `--set` overrides, `${...}` substitution, params files, child commands."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from bringup.profiles import (
    CONFIG_DIR,
    ProfileError,
    apply_override,
    load_profile,
    params_document,
    parse_profile,
    ros_parameters,
    select_nodes,
)
from bringup.supervisor import Supervisor
from tests.bringup.conftest import GRAPH

MINIMAL = {"nodes": [{"name": "a", "module": "pkg.a", "role": "actuator"}]}


def profile_of(**extra) -> dict:
    return {**MINIMAL, **extra}


def test_graph_profile_loads_with_defaults_and_role_order(tmp_path):
    p = load_profile(GRAPH, run_dir=str(tmp_path))
    assert p.name == "bringup_test" and p.run_dir == str(tmp_path)
    assert [n.name for n in p.nodes] == ["hand", "controller", "recorder"]
    assert [n.critical for n in p.nodes] == [True, True, False]
    assert p.discovery_range == "LOCALHOST" and p.ros_domain_id is None
    assert p.exit_when.node == "controller" and p.shutdown_timeout == 20.0
    assert [[n.name for n in s] for s in p.shutdown_stages()] == [
        ["controller"], ["hand"], ["recorder"]]
    hand = p.node("hand")
    assert hand.parameters["stop_file"] == f"{tmp_path}/stops.txt"
    assert hand.parameters["label"] == "hand of bringup_test"
    assert hand.env == {"BRINGUP_TEST_NODE": "hand"}


def test_stages_keep_reverse_start_order_within_a_role():
    p = parse_profile({"nodes": [
        {"name": n, "module": "m", "role": r} for n, r in
        [("s1", "sensor"), ("a1", "actuator"), ("s2", "sensor"), ("env", "controller"),
         ("rec", "recorder"), ("learn", "learning"), ("a2", "actuator")]]})
    assert [[n.name for n in s] for s in p.shutdown_stages()] == [
        ["env"], ["a2", "a1"], ["learn"], ["s2", "s1"], ["rec"]]


def test_stop_timeout_of_a_node_or_the_profile():
    p = parse_profile({"shutdown_timeout": 4, "nodes": [
        {"name": "a", "module": "m", "role": "sensor"},
        {"name": "b", "module": "m", "role": "learning", "stop_timeout": 30}]})
    assert [p.stop_timeout(n) for n in p.nodes] == [4.0, 30.0]


def test_set_overrides_parameters_with_yaml_values(tmp_path):
    p = load_profile(GRAPH, ["controller.exit_after=3", "hand.rate=2.5", "hand.label=two words",
                             "hand.motor.twist.id=13", "hand.ids=[1, 2.5]", "hand.flag=true",
                             "hand.path=${run_dir}/x", "shutdown_timeout=1",
                             "discovery_range=subnet", "ros_domain_id=7", "use_sim_time=true"],
                     run_dir=str(tmp_path))
    hand = p.node("hand")
    assert p.node("controller").parameters["exit_after"] == 3
    assert hand.parameters["rate"] == 2.5 and hand.parameters["label"] == "two words"
    assert hand.parameters["motor.twist.id"] == 13 and hand.parameters["flag"] is True
    assert hand.parameters["path"] == f"{tmp_path}/x"
    assert (p.shutdown_timeout, p.discovery_range, p.ros_domain_id, p.use_sim_time) == (
        1.0, "SUBNET", 7, True)
    assert ros_parameters(p, hand)["ids"] == [1.0, 2.5]  # one type per list for rcl


def test_set_replaces_a_nested_parameter():
    p = parse_profile(profile_of(nodes=[{"name": "a", "module": "m", "role": "sensor",
                                         "parameters": {"motor": {"id": 1, "dir": -1}}}]))
    p = apply_override(p, "a.motor.id=5")
    assert p.node("a").parameters == {"motor.dir": -1, "motor.id": 5}


@pytest.mark.parametrize("item, message", [
    ("nobody.x=1", "no node 'nobody'"),
    ("colour=red", "'colour' has no NODE. prefix and is not a setting"),
    ("a.x", "expected NODE.PARAM=VALUE"),
    ("a.x=[1, 2", "not valid YAML"),
    ("shutdown_timeout=-1", "positive number"),
    ("discovery_range=everywhere", "discovery_range must be one of"),
    ("ros_domain_id=300", "0..232"),
])
def test_bad_overrides_are_clear_errors(item, message):
    with pytest.raises(ProfileError, match=message):
        apply_override(parse_profile(MINIMAL), item)


def test_plain_commands_take_no_parameters():
    p = parse_profile({"nodes": [{"name": "job", "command": ["true"], "role": "learning"}]})
    assert p.node("job").ros is False
    with pytest.raises(ProfileError, match="not a ROS node"):
        apply_override(p, "job.x=1")


@pytest.mark.parametrize("data, message", [
    ({"nodes": []}, "non-empty list"),
    ({"nodes": [{"name": "a", "module": "m"}]}, "`role` must be one of"),
    ({"nodes": [{"name": "a", "module": "m", "command": ["x"], "role": "sensor"}]},
     "exactly one of `module` and `command`"),
    ({"nodes": [{"name": "a b", "module": "m", "role": "sensor"}]}, "letters, digits"),
    ({"nodes": [{"name": "a", "module": "m", "role": "sensor"}] * 2}, "two nodes are named"),
    (profile_of(exit_when={"node": "zz"}), "no node 'zz'"),
    (profile_of(exit_when={"node": "a", "exits": False}), "only `exits: true`"),
    (profile_of(colour="red"), "unknown key"),
    ({"nodes": [{"name": "a", "module": "m", "role": "sensor", "critical": "yes"}]},
     "`critical` must be true or false"),
    ({"nodes": [{"name": "a", "module": "m", "role": "sensor", "stop_timeout": 0}]},
     "stop_timeout must be a positive number"),
    ({"nodes": [{"name": "a", "command": ["x"], "role": "sensor", "parameters": {"p": 1}}]},
     "only a ROS node takes `parameters`"),
    ([1, 2], "a profile is a mapping"),
])
def test_bad_profiles_are_clear_errors(data, message):
    with pytest.raises(ProfileError, match=message):
        parse_profile(data)


def test_unknown_variable_and_unreadable_file(tmp_path):
    bad = tmp_path / "p.yaml"
    bad.write_text(yaml.safe_dump(profile_of(nodes=[{
        "name": "a", "module": "m", "role": "sensor", "parameters": {"x": "${rundir}"}}])))
    with pytest.raises(ProfileError, match=r"unknown \$\{rundir\}"):
        load_profile(bad)
    with pytest.raises(ProfileError, match="cannot read profile"):
        load_profile(tmp_path / "missing.yaml")
    bad.write_text("nodes: [")
    with pytest.raises(ProfileError, match="not valid YAML"):
        load_profile(bad)


@pytest.mark.parametrize("item, unknown", [
    ("learner.epoch=1", "mopac_ros.learner has no parameter epoch; its parameters: act_dim,"),
    ("hand_driver.current_limt=0.5", "has no parameter current_limt; its parameters: baud, "
                                     "bus_watchdog, command_timeout, current_limit,"),
    ("hand_driver.twist.idd=3", "has no parameter twist.idd;"),
])
def test_set_of_a_parameter_the_node_does_not_declare_is_refused(item, unknown):
    with pytest.raises(ProfileError, match=f"--set '{item}': .*{unknown}"):
        load_profile(CONFIG_DIR / "real.yaml", [item])
    load_profile(CONFIG_DIR / "real.yaml", ["hand_driver.twist.id=3"])  # a declared one is fine


def test_profile_file_parameters_are_checked_too_but_not_those_of_own_modules(tmp_path):
    typo = {"nodes": [{"name": "hand", "module": "openhand_driver.hand_driver",
                       "role": "actuator", "parameters": {"bus_watchdg": 1.0}}]}
    with pytest.raises(ProfileError, match=r"node hand: .* no parameter bus_watchdg"):
        parse_profile(typo)
    own = parse_profile(profile_of())  # pkg.a: not a node of this project, nothing to check
    assert apply_override(own, "a.anything=1").node("a").parameters == {"anything": 1}


def test_binary_file_and_mixed_list_are_profile_errors(tmp_path):
    binary = tmp_path / "p.yaml"
    binary.write_bytes(bytes(range(256)))
    with pytest.raises(ProfileError, match="not a text"):
        load_profile(binary)
    with pytest.raises(ProfileError, match="not a mix"):
        load_profile(CONFIG_DIR / "sim.yaml", ["learner.overrides=[1, a]"], str(tmp_path))


@pytest.mark.parametrize("args", [
    ["sim", "--set", "learner.epoch=1"],
    ["sim", "--set", "learner.overrides=[1, a]"],
    ["--config", "BINARY"],
])
def test_bad_configuration_exits_2_with_one_line(args, tmp_path):
    binary = tmp_path / "binary.yaml"
    binary.write_bytes(bytes(range(256)))
    result = subprocess.run(
        [sys.executable, "-m", "bringup", *[str(binary) if a == "BINARY" else a for a in args],
         "--run-dir", str(tmp_path / "run")], capture_output=True, text=True, timeout=60)
    assert result.returncode == 2, result.stdout + result.stderr
    assert result.stderr.startswith("bringup: error: ") and result.stderr.count("\n") == 1, \
        result.stderr
    assert not (tmp_path / "run").exists()


def test_a_graph_split_over_hosts_starts_its_part_and_checks_the_nodes_it_would_duplicate(
        tmp_path):
    full = load_profile(CONFIG_DIR / "real.yaml", run_dir=str(tmp_path))
    learner = load_profile(CONFIG_DIR / "real.yaml", ["learner.device=cpu"], str(tmp_path),
                           only=["learner"])
    robot = load_profile(CONFIG_DIR / "real.yaml", ["env.scene=knob"], str(tmp_path),
                         exclude=["learner"])
    assert [n.name for n in learner.nodes] == ["learner"] and learner.exit_when.node == "learner"
    assert learner.elsewhere == ("hand_driver", "valve_encoder", "tracker", "crane", "recorder",
                                 "env")
    assert [n.name for n in robot.nodes] == [n.name for n in full.nodes if n.name != "learner"]
    assert robot.exit_when is None and robot.elsewhere == ("learner",)
    assert robot.node("env").parameters["scene"] == "knob"
    assert Supervisor(full).exclusive_names() == ["mopac_env", "hand_driver", "sim",
                                                  "mopac_learner"]
    assert Supervisor(robot).exclusive_names() == ["mopac_env", "hand_driver", "sim"]
    assert Supervisor(learner).exclusive_names() == ["mopac_learner"]
    with pytest.raises(ProfileError, match="learner runs on another host"):
        load_profile(CONFIG_DIR / "real.yaml", ["learner.epochs=3"], str(tmp_path),
                     exclude=["learner"])
    with pytest.raises(ProfileError, match="no node 'lerner' in profile 'real'"):
        select_nodes(full, only=["lerner"])
    with pytest.raises(ProfileError, match="leaves no node"):
        select_nodes(full, exclude=[n.name for n in full.nodes])
    with pytest.raises(ProfileError, match="not both"):
        select_nodes(full, only=["env"], exclude=["learner"])


def test_split_and_subnet_on_the_command_line(tmp_path):
    def bringup(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-m", "bringup", "real", *args], text=True,
                              capture_output=True, timeout=60)

    dry = bringup("--except", "learner,tracker", "--dry-run", "--run-dir", str(tmp_path / "a"))
    assert dry.returncode == 0, dry.stderr
    started = [line.split(":")[0] for line in dry.stdout.splitlines()[:-1]]
    assert started == ["hand_driver", "valve_encoder", "crane", "recorder", "env"]
    snapshot = yaml.safe_load((tmp_path / "a" / "params" / "profile.yaml").read_text())
    assert snapshot["elsewhere"] == ["tracker", "learner"] and snapshot["exit_when"] is None
    both = bringup("--only", "learner", "--except", "env", "--dry-run")
    assert both.returncode == 2 and "not allowed with argument" in both.stderr
    env = {k: v for k, v in os.environ.items() if k != "ROS_DOMAIN_ID"}
    default_domain = subprocess.run(
        [sys.executable, "-m", "bringup", "real", "--only", "learner", "--set",
         "discovery_range=SUBNET", "--run-dir", str(tmp_path / "b")], env=env, text=True,
        capture_output=True, timeout=60)
    assert default_domain.returncode == 2
    assert "discovery SUBNET on ROS's default domain 0" in default_domain.stderr
    assert not (tmp_path / "b").exists()  # refused before anything was written or started


def test_run_dir_stamp_and_profile_substitution(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    f = tmp_path / "p.yaml"
    f.write_text(yaml.safe_dump(profile_of(profile="demo", run_dir="runs/${profile}-${stamp}")))
    p = load_profile(f, stamp="20260101-000000")
    assert p.run_dir == str(tmp_path / "runs" / "demo-20260101-000000")


def test_repo_substitution_names_the_project_folder_wherever_bringup_starts(tmp_path,
                                                                            monkeypatch):
    monkeypatch.chdir(tmp_path)
    f = tmp_path / "p.yaml"
    xml = "${repo}/apriltag_tracker/config/fastdds_large_images.xml"
    f.write_text(yaml.safe_dump(profile_of(env={"FASTRTPS_DEFAULT_PROFILES_FILE": xml}, nodes=[
        {"name": "a", "module": "m", "role": "sensor", "args": ["${repo}/bringup"],
         "parameters": {"file": "${repo}/apriltag_tracker/config/tracker_sim.yaml"}}])))
    p = load_profile(f)
    root = Path(__file__).resolve().parents[2]
    assert Path(p.env["FASTRTPS_DEFAULT_PROFILES_FILE"]).is_file()
    assert Path(p.env["FASTRTPS_DEFAULT_PROFILES_FILE"]).parent.parent.parent == root
    assert p.node("a").args == [str(root / "bringup")]
    assert Path(p.node("a").parameters["file"]).is_file()


def test_params_document_is_ros_parameters_for_any_node_name():
    p = parse_profile(profile_of(use_sim_time=True, nodes=[
        {"name": "sim", "module": "m", "role": "actuator",
         "parameters": {"use_sim_time": False, "scene": "valve", "ids": [1, 2]}},
        {"name": "env", "module": "m", "role": "controller", "parameters": {"dt": 0.2}}]))
    sim = yaml.safe_load(params_document(p, p.node("sim")))
    env = yaml.safe_load(params_document(p, p.node("env")))
    assert sim == {"/**": {"ros__parameters": {"use_sim_time": False, "scene": "valve",
                                               "ids": [1, 2]}}}
    assert env["/**"]["ros__parameters"] == {"dt": 0.2, "use_sim_time": True}
    assert "ids: [1, 2]" in params_document(p, p.node("sim"))


@pytest.mark.parametrize("value, message", [
    ([], "empty list"), (None, "null"), ([1, "a"], "not a mix"),
    ({"a": [{"b": 1}]}, "a list must hold only")])
def test_values_rcl_cannot_take_are_rejected(value, message):
    p = parse_profile(profile_of(nodes=[{"name": "a", "module": "m", "role": "sensor",
                                         "parameters": {"x": value}}]))
    with pytest.raises(ProfileError, match=message):
        ros_parameters(p, p.node("a"))


def test_commands_and_environment_of_the_children(tmp_path, monkeypatch):
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "SUBNET")
    monkeypatch.setenv("ROS_DOMAIN_ID", "42")
    p = load_profile(GRAPH, ["ros_domain_id=17"], run_dir=str(tmp_path))
    s = Supervisor(p, python="/py")
    hand = p.node("hand")
    assert s.command(hand) == ["/py", "-m", "tests.bringup.graph_node", "--ros-args",
                               "--params-file", str(tmp_path / "params" / "hand.yaml")]
    env = s.environment(hand)
    # the profile's LOCALHOST, not the shell's SUBNET: made by bringup's Fast DDS profile
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SYSTEM_DEFAULT"
    assert env["FASTRTPS_DEFAULT_PROFILES_FILE"].endswith("bringup/config/fastdds_localhost.xml")
    assert env["ROS_DOMAIN_ID"] == "17" and env["BRINGUP_TEST_NODE"] == "hand"
    assert env["PYTHONUNBUFFERED"] == "1"
    assert Path(env["ROS_LOG_DIR"]) == tmp_path / "logs" / "ros"
    p = load_profile(GRAPH, run_dir=str(tmp_path))
    assert Supervisor(p).environment(hand)["ROS_DOMAIN_ID"] == "42"  # null: the environment's


def test_prepare_writes_params_and_the_resolved_profile(tmp_path):
    p = load_profile(GRAPH, ["hand.rate=5.0"], run_dir=str(tmp_path))
    Supervisor(p).prepare()
    assert sorted(f.name for f in (tmp_path / "params").iterdir()) == [
        "controller.yaml", "hand.yaml", "profile.yaml", "recorder.yaml"]
    snapshot = yaml.safe_load((tmp_path / "params" / "profile.yaml").read_text())
    assert snapshot["nodes"][0]["parameters"]["rate"] == 5.0
    assert parse_profile(snapshot).node("hand").parameters["rate"] == 5.0
