"""The training device: checked before anything trains, never another than the one asked for;
acting copies of the policy in CPU memory whatever the device."""

from __future__ import annotations

import pytest
import torch

from mopac_core.agents import make_agent
from mopac_core.device import select_device, training_device
from mopac_core.termination import termination_fn
from mopac_core.trainer import TrainConfig, Trainer
from tests.mopac_core.tiny import tiny_config


def test_cpu_changes_nothing_and_unknown_devices_are_refused():
    assert select_device("cpu") == torch.device("cpu")
    assert torch.get_default_device() == torch.device("cpu")
    for name, message in (("gpu", "not a torch device"), ("meta", "training runs on cpu or cuda"),
                          ("cuda:7", "CUDA")):
        with pytest.raises(ValueError, match=message):
            training_device(name)


@pytest.mark.skipif(torch.cuda.is_available(), reason="this machine has CUDA: cuda is usable")
def test_cuda_without_a_cuda_device_is_refused_before_a_run_starts(tmp_path):
    with pytest.raises(ValueError, match=r"device 'cuda': this torch \(.*\) has no CUDA device"):
        training_device("cuda")
    cfg = TrainConfig(env="InvertedPendulum-v5", algo="sac", steps=200, out=str(tmp_path / "r"),
                      device="cuda")
    with pytest.raises(ValueError, match="no CUDA device"):
        Trainer(cfg, tiny_config(cfg.env, "sac"))
    assert not (tmp_path / "r").exists()
    assert torch.get_default_device() == torch.device("cpu")


@pytest.mark.parametrize("algo", ["mopac", "mbrl"])
def test_actor_state_is_a_cpu_copy(algo):
    env = "InvertedPendulum-v5"
    agent = make_agent(4, 1, tiny_config(env, algo), termination_fn(env))
    state = agent.actor_state()["policy" if algo == "mopac" else "model"]
    module = agent.sac.policy if algo == "mopac" else agent.model
    assert state.keys() == module.state_dict().keys()
    assert all(t.device.type == "cpu" for t in state.values())
    before = {k: v.clone() for k, v in state.items()}
    with torch.no_grad():
        for p in module.parameters():
            p.add_(1.0)
    assert all(torch.equal(before[k], state[k]) for k in state)  # a copy, not a view
