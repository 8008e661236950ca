"""Gymnasium environments for training: creation with actions rescaled to [-1, 1], and the
state needed to continue an episode exactly after a checkpoint."""

from __future__ import annotations

from importlib.metadata import entry_points
from typing import Any

import gymnasium as gym
import numpy as np

ENV_ENTRY_POINTS = "mopac_core.envs"
"""entry-point group of installed packages' envs: the name is an id prefix (`OpenHand`), the value
the module whose import registers those ids and their termination functions"""


def import_env_module(env_id: str) -> None:
    """Import the module an installed package declares for `env_id`'s prefix, if any."""
    for entry in entry_points(group=ENV_ENTRY_POINTS):
        if env_id.startswith(entry.name):
            entry.load()


def make_env(env_id: str, max_episode_steps: int | None = None) -> gym.Env:
    """gym.make(env_id) with Box actions rescaled to [-1, 1] (agents always act in [-1, 1]);
    `max_episode_steps` replaces the id's time limit (None: the registered one)."""
    import_env_module(env_id)
    env = gym.make(env_id, max_episode_steps=max_episode_steps)
    space = env.action_space
    if not isinstance(space, gym.spaces.Box):
        raise ValueError(f"{env_id}: only continuous (Box) action spaces are supported")
    if not (np.all(space.low == -1.0) and np.all(space.high == 1.0)):
        ones = np.ones(space.shape, np.float32)
        env = gym.wrappers.RescaleAction(env, -ones, ones)
    return env


def env_state(env: gym.Env) -> dict[str, Any]:
    """What `restore_env_state` needs to continue the current episode identically: the
    time-limit counters, the env's RNG, the MuJoCo integration state, and whatever the env
    returns from an optional `get_extra_state()`."""
    base = env.unwrapped
    state: dict[str, Any] = {"elapsed": _time_limit_steps(env),
                             "np_random": base.np_random.bit_generator.state}
    if hasattr(base, "data") and hasattr(base, "model"):
        import mujoco

        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        buf = np.empty(mujoco.mj_stateSize(base.model, spec))
        mujoco.mj_getState(base.model, base.data, buf, spec)
        state["mujoco"] = buf
    elif hasattr(base, "state"):
        state["state"] = np.array(base.state, copy=True)
    if hasattr(base, "get_extra_state"):
        state["extra"] = base.get_extra_state()
    return state


def restore_env_state(env: gym.Env, state: dict[str, Any]) -> None:
    """Inverse of `env_state`, on an env made by `make_env` with the same id and reset once."""
    base = env.unwrapped
    wrapper = env
    for steps in state["elapsed"]:
        while not isinstance(wrapper, gym.wrappers.TimeLimit):
            wrapper = wrapper.env
        wrapper._elapsed_steps = steps
        wrapper = wrapper.env
    base.np_random.bit_generator.state = state["np_random"]
    if "mujoco" in state:
        import mujoco

        mujoco.mj_setState(base.model, base.data, state["mujoco"],
                           mujoco.mjtState.mjSTATE_INTEGRATION)
        mujoco.mj_forward(base.model, base.data)
    elif "state" in state:
        base.state = state["state"]
    if "extra" in state:
        base.set_extra_state(state["extra"])


def _time_limit_steps(env: gym.Env) -> list[int]:
    steps, wrapper = [], env
    while isinstance(wrapper, gym.Wrapper):
        if isinstance(wrapper, gym.wrappers.TimeLimit):
            steps.append(wrapper._elapsed_steps)
        wrapper = wrapper.env
    return steps
