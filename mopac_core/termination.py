"""Known termination functions of the Gymnasium v5 MuJoCo tasks, on batches of model states.

Each maps next_obs [B, o] to a bool tensor [B]; the model has no termination head, so rollouts
use these. A task without an entry never terminates (HalfCheetah, Swimmer, Reacher, ...). Other
packages add their tasks' functions with `register` (the simulated hand's gaiting task does, when
its envs are imported).
"""

from __future__ import annotations

from collections.abc import Callable

import torch

TerminationFn = Callable[[torch.Tensor], torch.Tensor]


def _hopper(next_obs: torch.Tensor) -> torch.Tensor:
    z, angle = next_obs[:, 0], next_obs[:, 1]
    healthy = ((next_obs[:, 1:].abs() < 100).all(-1) & (z > 0.7) & (angle.abs() < 0.2)
               & torch.isfinite(next_obs).all(-1))
    return ~healthy


def _walker2d(next_obs: torch.Tensor) -> torch.Tensor:
    z, angle = next_obs[:, 0], next_obs[:, 1]
    healthy = (z > 0.8) & (z < 2.0) & (angle > -1.0) & (angle < 1.0) & torch.isfinite(
        next_obs).all(-1)
    return ~healthy


def _ant(next_obs: torch.Tensor) -> torch.Tensor:
    z = next_obs[:, 0]
    return ~((z >= 0.2) & (z <= 1.0) & torch.isfinite(next_obs).all(-1))


def _inverted_pendulum(next_obs: torch.Tensor) -> torch.Tensor:
    return ~(torch.isfinite(next_obs).all(-1) & (next_obs[:, 1].abs() <= 0.2))


def _inverted_double_pendulum(next_obs: torch.Tensor) -> torch.Tensor:
    # obs = [x, sin q1, sin q2, cos q1, cos q2, ...]; tip height y = 0.6 cos q1 + 0.6 cos(q1 + q2)
    sin1, sin2, cos1, cos2 = next_obs[:, 1], next_obs[:, 2], next_obs[:, 3], next_obs[:, 4]
    y = 0.6 * cos1 + 0.6 * (cos1 * cos2 - sin1 * sin2)
    return y <= 1.0


def _never(next_obs: torch.Tensor) -> torch.Tensor:
    return torch.zeros(len(next_obs), dtype=torch.bool)


TERMINATIONS: dict[str, TerminationFn] = {
    "Hopper": _hopper,
    "Walker2d": _walker2d,
    "Ant": _ant,
    "InvertedPendulum": _inverted_pendulum,
    "InvertedDoublePendulum": _inverted_double_pendulum,
}


def register(name: str, fn: TerminationFn) -> None:
    """Make `fn` the termination function of the Gymnasium ids named `name-v*`."""
    TERMINATIONS[name] = fn


def termination_fn(env_id: str) -> TerminationFn:
    """The termination function of a Gymnasium id such as `Hopper-v5` (never, if unknown)."""
    from mopac_core.envs import import_env_module

    import_env_module(env_id)
    return TERMINATIONS.get(env_id.split(":")[-1].split("-")[0], _never)
