"""The torch device training runs on: `cpu` (the default) or an accelerator torch here has; and
the precision of model predictive rollouts (`mpr.bf16`: float32, bfloat16, or bfloat16 only
where the CPU computes it natively).

On `cpu` nothing is changed. Another device becomes this process's default device
(`torch.set_default_device`), so networks, buffers' batches and every tensor training makes live
there; numpy leaves and enters through `.cpu()` / `torch.as_tensor`. Acting copies of the policy
(`Agent.actor_state`) are always CPU tensors, so the process that acts needs no accelerator.
"""

from __future__ import annotations

import torch

DEVICE_TYPES = ("cpu", "cuda")


def training_device(name: str) -> torch.device:
    """The device `name` (`cpu`, `cuda`, `cuda:1`) names, checked: ValueError when torch here
    cannot use it (training never moves to another device than the one asked for)."""
    try:
        device = torch.device(name)
    except RuntimeError:
        raise ValueError(f"device {name!r}: not a torch device (cpu, cuda, cuda:N)") from None
    if device.type not in DEVICE_TYPES:
        raise ValueError(f"device {name!r}: training runs on {' or '.join(DEVICE_TYPES)}")
    if device.type == "cuda":
        if not torch.cuda.is_available():
            raise ValueError(f"device {name!r}: this torch ({torch.__version__}) has no CUDA "
                             "device here; use cpu, or install a CUDA build of torch")
        if device.index is not None and device.index >= torch.cuda.device_count():
            raise ValueError(f"device {name!r}: only {torch.cuda.device_count()} CUDA device(s)")
    return device


def select_device(name: str) -> torch.device:
    """Make the checked `training_device(name)` this process's default device and return it
    (on `cpu`, nothing changes)."""
    device = training_device(name)
    if device.type != "cpu":
        torch.set_default_device(device)
    return device


def native_bf16() -> bool:
    """True when this CPU computes bfloat16 natively (AMX tiles or AVX512-BF16), as torch's CPU
    dispatch detects it. ValueError when this torch cannot tell."""
    try:
        return bool(torch.cpu._is_amx_tile_supported() or torch.cpu._is_avx512_bf16_supported())
    except AttributeError:
        raise ValueError(f"torch {torch.__version__} cannot tell whether this CPU has native "
                         "bfloat16: set mpr.bf16 to True or False") from None


def mpr_precision(setting: bool | str) -> tuple[bool, str]:
    """(whether MPR runs in bfloat16, a line saying which and why) for `mpr.bf16` = `setting`:
    False (float32), True (bfloat16 autocast) or "auto" (bfloat16 only where native). Without
    native support a bfloat16 autocast is emulated and much slower (docs/benchmarks/study.md),
    so `auto` picks float32 there. ValueError for another value."""
    if not (setting is True or setting is False or setting == "auto"):
        raise ValueError(f"mpr.bf16 must be False, True or 'auto', not {setting!r}")
    if setting == "auto":
        if native_bf16():
            return True, "MPR precision: bfloat16 (mpr.bf16=auto: native bfloat16 on this CPU)"
        return False, "MPR precision: float32 (mpr.bf16=auto: no native bfloat16 on this CPU)"
    name = "bfloat16" if setting else "float32"
    return setting, f"MPR precision: {name} (mpr.bf16={setting})"
