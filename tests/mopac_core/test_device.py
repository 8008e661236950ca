"""The training device: checked before anything trains, never another than the one asked for;
acting copies of the policy in CPU memory whatever the device. MPR's precision: `mpr.bf16=auto`
is bfloat16 exactly where the CPU has it natively."""

from __future__ import annotations

import os

import pytest
import torch

from mopac_core.agents import make_agent
from mopac_core.device import mpr_precision, native_bf16, select_device, training_device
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


def _cpu_flags() -> set[str]:
    with open("/proc/cpuinfo") as f:
        return {flag for line in f if line.startswith("flags") for flag in line.split()[2:]}


@pytest.mark.skipif(not os.path.exists("/proc/cpuinfo"), reason="reads Linux's CPU flags")
def test_native_bf16_agrees_with_the_kernels_cpu_flags():
    flags = _cpu_flags()
    assert native_bf16() == bool({"amx_tile", "avx512_bf16"} & flags)


def test_mpr_precision_auto_follows_the_cpu_and_bad_settings_are_refused():
    assert mpr_precision(False) == (False, "MPR precision: float32 (mpr.bf16=False)")
    assert mpr_precision(True) == (True, "MPR precision: bfloat16 (mpr.bf16=True)")
    bf16, line = mpr_precision("auto")
    assert bf16 == native_bf16()
    assert line.startswith(f"MPR precision: {'bfloat16' if bf16 else 'float32'} (mpr.bf16=auto")
    for bad in ("yes", 1, 0, None):
        with pytest.raises(ValueError, match=r"mpr\.bf16 must be False, True or 'auto'"):
            mpr_precision(bad)


def test_the_mopac_agent_runs_mpr_at_the_resolved_precision():
    cfg = tiny_config("InvertedPendulum-v5", "mopac")
    cfg.mpr.bf16 = "auto"
    agent = make_agent(4, 1, cfg, termination_fn("InvertedPendulum-v5"))
    assert agent._mpr.bf16 is native_bf16() and agent.precision == mpr_precision("auto")[1]
    assert agent.cfg.mpr.bf16 == "auto"  # the setting as asked is what a checkpoint keeps
    cfg.mpr.bf16 = "sometimes"
    with pytest.raises(ValueError, match=r"mpr\.bf16"):
        make_agent(4, 1, cfg, termination_fn("InvertedPendulum-v5"))
