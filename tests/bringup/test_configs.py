"""The shipped profiles bringup/config/*.yaml and the packages' parameter files
(PACKAGE/config/*.yaml): they load, name modules that exist and only parameters their nodes
declare."""

from __future__ import annotations

import pytest
import yaml

from bringup.__main__ import module_exists
from bringup.profiles import (
    CONFIG_DIR,
    PROFILES,
    SHUTDOWN_ORDER,
    declared_parameters,
    flatten,
    load_profile,
)
from tests.bringup.test_node_parameters import NODES

PARAMS_FILES = sorted(p for p in CONFIG_DIR.parents[1].glob("*/config/*.yaml")
                      if p.parent != CONFIG_DIR)

# Node modules being written at the same time as bringup (issue 7). Remove a name once its
# module exists: from then on a typo in a profile fails this test.
PENDING = {"mopac_ros.offline"}


@pytest.mark.parametrize("name", PROFILES)
def test_profile_loads_and_its_modules_exist(name, tmp_path):
    p = load_profile(CONFIG_DIR / f"{name}.yaml", run_dir=str(tmp_path))
    assert p.name == name and p.discovery_range == "LOCALHOST"
    assert p.exit_when is not None, "every shipped profile ends by itself"
    assert all(n.role in SHUTDOWN_ORDER for n in p.nodes)
    missing = {n.module for n in p.nodes if n.module and not module_exists(n.module)}
    assert missing <= PENDING, f"modules not found: {missing - PENDING}"


def test_shipped_profiles_are_the_designed_graphs(tmp_path):
    sim, real, offline, gaiting = (load_profile(CONFIG_DIR / f"{n}.yaml", run_dir=str(tmp_path))
                                   for n in ("sim", "real", "offline", "sim_gaiting"))
    assert {n.module for n in gaiting.nodes} == {n.module for n in sim.nodes}
    assert {n.module for n in sim.nodes} == {
        "mopac_ros.sim", "apriltag_tracker.tracker", "mopac_ros.env", "mopac_ros.learner",
        "mopac_ros.recorder"}
    assert {n.module for n in real.nodes} == {
        "openhand_driver.hand_driver", "openhand_driver.valve_encoder",
        "apriltag_tracker.tracker", "reset_crane.crane", "mopac_ros.env", "mopac_ros.learner",
        "mopac_ros.recorder"}
    assert [n.ros for n in offline.nodes] == [False]
    assert offline.nodes[0].args[:2] == ["train", str(tmp_path)]
    # sim time everywhere but in the sim, which publishes /clock
    assert sim.use_sim_time and sim.node("sim").parameters["use_sim_time"] is False
    assert not real.use_sim_time
    for p in (sim, real):
        assert p.exit_when.node == "learner" and p.node("learner").parameters["epochs"] > 0
        assert p.node("env").role == "controller" and p.nodes[-1].name == "env"
        assert p.node("learner").parameters["run_dir"] == str(tmp_path)
    assert {n.name for n in real.nodes if n.role == "actuator"} == {"hand_driver", "crane"}


BUS_LINKS = {"hand_driver": "hand", "valve_encoder": "valve", "crane": "crane"}


def test_the_twin_profile_is_the_real_one_with_the_twins_ports_and_camera(tmp_path):
    """Only the ports, the camera source (with the sim camera's calibration) and the tag differ;
    the twin starts first, is ready before the others start and is stopped last."""
    real, twin = (load_profile(CONFIG_DIR / f"{n}.yaml", run_dir=str(tmp_path))
                  for n in ("real", "twin"))
    first = twin.nodes[0]
    assert first.module == "mopac_ros.sim.twin_node" and first.role == SHUTDOWN_ORDER[-1]
    links = first.parameters["link_dir"]
    assert first.ready_file == f"{links}/ready" and links.startswith(str(tmp_path))
    assert [n.name for n in twin.nodes[1:]] == [n.name for n in real.nodes]
    camera = {"source": "", "calibration_file": "", "tag_size": 0.0288}
    for r, t in zip(real.nodes, twin.nodes[1:], strict=True):
        differ = {k for k in {*r.parameters, *t.parameters}
                  if r.parameters.get(k) != t.parameters.get(k)}
        if r.name == "tracker":
            assert {k: t.parameters[k] for k in differ} == camera
            assert t.args[-2].endswith("tracker_sim.yaml") and not r.args
        else:
            assert differ <= {"port"} and (r.args, r.role, r.critical) == (t.args, t.role,
                                                                           t.critical)
            if differ:
                assert t.parameters["port"] == f"{links}/{BUS_LINKS[r.name]}"
    for key in ("use_sim_time", "discovery_range", "shutdown_timeout", "env"):
        assert getattr(real, key) == getattr(twin, key)


@pytest.mark.parametrize("name", PROFILES)
def test_every_parameter_of_a_shipped_profile_is_declared_by_its_node(name):
    """Read from the file itself, not through load_profile (which refuses unknown names)."""
    data = yaml.safe_load((CONFIG_DIR / f"{name}.yaml").read_text())
    for node in data["nodes"]:
        if not node.get("ros", "module" in node):
            continue
        declared = declared_parameters()[node["module"]]  # every ROS node is a project node
        unknown = set(flatten(node.get("parameters") or {})) - declared
        assert not unknown, f"{name}: {node['name']} has no parameter(s) {sorted(unknown)}"


@pytest.mark.parametrize("path", PARAMS_FILES, ids=lambda p: f"{p.parent.parent.name}/{p.name}")
def test_every_parameter_of_a_shipped_params_file_is_declared_by_its_node(path):
    modules = {node: module for module, (node, _) in NODES.items()}
    for node, body in yaml.safe_load(path.read_text()).items():
        unknown = set(flatten(body["ros__parameters"])) - declared_parameters()[modules[node]]
        assert not unknown, f"{path}: {node} has no parameter(s) {sorted(unknown)}"
