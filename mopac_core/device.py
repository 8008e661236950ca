"""The torch device training runs on: `cpu` (the default) or an accelerator torch here has.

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
