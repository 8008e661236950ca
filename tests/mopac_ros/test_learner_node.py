"""The learner node on start-up: a checkpoint it cannot use (damaged, or made with other
settings) stops it with one line saying why; asked to, it continues with the checkpoint's
settings."""

from __future__ import annotations

from mopac_ros.learner.learning import Learner, LearnerConfig
from tests.ros_helpers import NodeProcess, wait_until

TASK = "InvertedPendulum-v5"
OVERRIDES = ["random_steps=50", "epoch_length=50"]


def _saved_learner(run) -> None:
    Learner(LearnerConfig(algo="sac", task=TASK, run_dir=str(run), overrides=OVERRIDES),
            quiet=True).finish()  # saved, the run folder let go


def _exit(node: NodeProcess) -> tuple[int, str]:
    """(exit code, output) of a node expected to exit by itself; stopped if it does not."""
    with node:
        wait_until(lambda: not node.alive(), 120, what="the learner to exit")
    return node.proc.returncode, node.output()


def test_a_checkpoint_made_with_other_settings_stops_the_node_in_one_line(ros_domain_id,
                                                                            tmp_path):
    run = tmp_path / "run"
    _saved_learner(run)
    params = {"algo": "mbpo", "task": TASK, "run_dir": str(run), "plot": False,
              "overrides": ["random_steps=50", "epoch_length=60"]}
    code, output = _exit(NodeProcess("mopac_ros.learner", ros_domain_id, params))
    assert code == 1
    assert output.count("\n") == 1 and output.startswith(f"mopac_learner: {run}: the checkpoint")
    assert "algo: checkpoint 'sac', requested 'mbpo'" in output
    assert "agent.epoch_length: checkpoint 50, requested 60" in output

    with NodeProcess("mopac_ros.learner", ros_domain_id,
                     {**params, "keep_checkpoint_settings": True}) as kept:
        wait_until(lambda: "resumed from" in kept.output(), 120, what=kept.output())
        assert "keeping the checkpoint's settings: algo: checkpoint 'sac'" in kept.output()


def test_a_damaged_checkpoint_stops_the_node_in_one_line(ros_domain_id, tmp_path):
    run = tmp_path / "run"
    _saved_learner(run)
    path = run / "checkpoint.pt"
    path.write_bytes(path.read_bytes()[:50])
    code, output = _exit(NodeProcess("mopac_ros.learner", ros_domain_id, {
        "algo": "sac", "task": TASK, "run_dir": str(run), "overrides": OVERRIDES}))
    assert code == 1
    assert output == f"mopac_learner: {path}: truncated or corrupt checkpoint " \
                     "(File is not a zip file)\n"
