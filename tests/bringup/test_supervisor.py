"""The supervisor over real processes and real DDS: `python -m bringup --config graph.yaml`.

graph.yaml starts hand (actuator), controller, recorder (non-critical); the documented shutdown
order is controller, hand, recorder. Each test node writes the stop signal it got to stops.txt.
"""

from __future__ import annotations

import os
import signal
import sys

import yaml

from tests.bringup.conftest import ROOT
from tests.ros_helpers import NodeProcess, ros_env, wait_until

HEARD = "[controller] [INFO]"


def test_starts_prefixes_logs_and_stops_in_role_order_on_sigint(bringup):
    b = bringup()
    b.wait_for(HEARD)
    b.wait_for("[recorder] [INFO]")
    assert "[hand] up: label='hand of bringup_test' use_sim_time=False" in b.output()
    assert b.stop(signal.SIGINT, timeout=60) == 0, b.output()
    assert b.stops() == ["controller SIGINT", "hand SIGINT", "recorder SIGINT"]
    out = b.output()
    assert out.index("stopping controller: controller") < out.index("stopping actuator: hand") \
        < out.index("stopping recorder: recorder")
    assert f"[bringup] run folder: {b.run_dir}" in out.splitlines()[-1]
    # each node's own lines, unprefixed, in RUN_DIR/logs/NAME.log
    log = (b.run_dir / "logs" / "controller.log").read_text()
    assert "[controller]: heard 1: hand" in log and "exiting after SIGINT" in log
    assert "[hand]" not in log
    # the params file works for a node started by hand, and carries ${run_dir} resolved
    params = yaml.safe_load((b.run_dir / "params" / "hand.yaml").read_text())
    assert params == {"/**": {"ros__parameters": {
        "publish": "/bringup_test/state", "rate": 20.0, "stop_file": f"{b.run_dir}/stops.txt",
        "label": "hand of bringup_test", "use_sim_time": False}}}


def test_killed_critical_node_shuts_the_graph_down_in_order(bringup):
    b = bringup()
    b.wait_for(HEARD)
    os.kill(b.pid("hand"), signal.SIGKILL)
    assert b.wait_exit() == 1, b.output()
    out = b.output()
    assert "FATAL: critical node hand died (killed by SIGKILL while running)" in out
    assert b.stops() == ["controller SIGINT", "recorder SIGINT"]
    assert out.index("FATAL") < out.index("stopping controller") < out.index("stopping recorder")


def test_dead_non_critical_node_is_logged_and_the_graph_runs_on(bringup):
    b = bringup()
    b.wait_for(HEARD)
    os.kill(b.pid("recorder"), signal.SIGKILL)
    b.wait_for("WARNING: non-critical node recorder died (killed by SIGKILL while running)")
    seen = len(b.output())
    wait_until(lambda: HEARD in b.output()[seen:], 30, what="the controller still hearing")
    assert b.alive()
    assert b.stop(signal.SIGINT, timeout=60) == 0, b.output()
    assert b.stops() == ["controller SIGINT", "hand SIGINT"]


def test_exit_when_node_finishing_ends_the_run_with_success(bringup):
    b = bringup(["--set", "controller.exit_after=5"])
    assert b.wait_exit() == 0, b.output()
    out = b.output()
    assert "[controller] exiting after 5 messages" in out
    assert "controller finished (exit 0): the main job is done" in out
    assert b.stops() == ["hand SIGINT", "recorder SIGINT"]


def test_node_ignoring_sigint_gets_sigterm_then_sigkill(bringup):
    b = bringup(["--set", "controller.ignore_signals=true", "--set", "shutdown_timeout=1"])
    b.wait_for(HEARD)
    assert b.stop(signal.SIGTERM, timeout=60) == 0, b.output()
    out = b.output()
    assert "controller still running: sending SIGTERM" in out
    assert "controller still running: sending SIGKILL" in out
    assert "killed by SIGKILL after SIGINT, SIGTERM, SIGKILL" in out
    assert b.stops() == ["hand SIGINT", "recorder SIGINT"]


def test_plain_commands_and_failed_jobs(bringup, tmp_path):
    config = tmp_path / "jobs.yaml"
    config.write_text(yaml.safe_dump({
        "profile": "jobs", "exit_when": {"node": "job"}, "nodes": [
            {"name": "info", "module": "platform", "ros": False, "role": "sensor",
             "critical": False},
            {"name": "job", "command": [sys.executable, "-c", "import sys; print(sys.argv[1:])"],
             "args": ["${run_dir}/out"], "role": "learning"}]}))
    b = bringup(config=config)
    assert b.wait_exit() == 0, b.output()
    assert f"[job] ['{b.run_dir}/out']" in b.output()
    assert "[info] " in b.output()
    config.write_text(config.read_text().replace("print(sys.argv[1:])", "sys.exit(3)"))
    b = bringup(config=config)
    assert b.wait_exit() == 1, b.output()
    assert "FATAL: critical node job died (exit 3 while running)" in b.output()


def test_missing_module_is_an_error_before_anything_starts(bringup, tmp_path):
    config = tmp_path / "bad.yaml"
    config.write_text("nodes: [{name: x, module: no_such_package.node, role: sensor}]\n")
    b = bringup(config=config)
    assert b.wait_exit(60) == 2
    assert "no such module for x (no_such_package.node)" in b.output()
    assert not b.run_dir.exists()


def test_params_file_of_a_dry_run_starts_the_node_by_hand(bringup, ros_domain_id):
    b = bringup(["--dry-run", "--set", "controller.label=by hand"])
    assert b.wait_exit(60) == 0, b.output()
    params = b.run_dir / "params" / "controller.yaml"
    assert f"controller: {sys.executable} -m tests.bringup.graph_node --ros-args --params-file " \
           f"{params}" in b.output()
    with NodeProcess("tests.bringup.graph_node", ros_domain_id,
                     args=["--ros-args", "--params-file", str(params)],
                     env=ros_env(ros_domain_id, PYTHONPATH=str(ROOT))) as node:
        wait_until(lambda: "up: label='by hand'" in node.output(), 60, what="the node's start")


def test_repeated_ctrl_c_hurries_the_shutdown(bringup):
    # with a 600 s stage timeout, only the repeated signals can end this within the test's wait
    b = bringup(["--set", "controller.ignore_signals=true", "--set", "shutdown_timeout=600"])
    b.wait_for(HEARD)
    for expected in ("stopping controller", "sending SIGTERM", "sending SIGKILL"):
        os.kill(b.proc.pid, signal.SIGINT)
        b.wait_for(expected)
    assert b.wait_exit() == 0, b.output()
    assert b.output().count("signal received again: hurrying this stage") == 2
    assert b.stops() == ["hand SIGINT", "recorder SIGINT"]


def test_a_ready_file_holds_the_next_start_and_the_hardware_role_stops_last(tmp_path,
                                                                           ros_domain_id):
    """The first node makes its ready file a second after it starts (over a stale one bringup
    deletes first); the second starts only then, and shutdown stops the hardware last."""
    run = tmp_path / "run"
    run.mkdir()
    (run / "ready").write_text("stale\n")
    profile = {"nodes": [
        {"name": "hw", "command": ["sh", "-c", "sleep 1; echo fresh > ${run_dir}/ready; "
                                   "exec sleep 600"],
         "role": "hardware", "ready_file": "${run_dir}/ready"},
        {"name": "user", "command": ["sh", "-c", "cat ${run_dir}/ready; exec sleep 600"],
         "role": "controller"}]}
    config = tmp_path / "ready.yaml"
    config.write_text(yaml.safe_dump(profile))
    b = NodeProcess("bringup", ros_domain_id, args=["--config", str(config), "--run-dir",
                                                    str(run)])
    try:
        wait_until(lambda: "[user] " in b.output(), 60, what="the second node's output")
        out = b.output()
        assert "[user] fresh" in out and "stale" not in out, out
        assert out.index("hw is ready") < out.index("started user")
    finally:
        assert b.stop(signal.SIGINT, timeout=60) == 0, b.output()
    out = b.output()
    assert out.index("stopping controller: user") < out.index("stopping hardware: hw"), out
