"""Gymnasium envs of the simulated Model Q; importing this module registers them.

`OpenHandValve-v0` (penta-valve), `OpenHandKnob-v0` (round knob) and `OpenHandGaiting-v0`:
Box(-1, 1, (4,)) actions (servo goals, see `ActionMap`), 50 steps per episode, observation and
reward from the same task code the env node runs on the robot (`mopac_ros.tasks`).
"""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium as gym
import mujoco
import numpy as np

from mopac_core import config, termination
from mopac_ros.sim.hand_model.model import Randomization
from mopac_ros.sim.hand_sim import HandSim
from mopac_ros.tasks import (
    CONTROL_DT,
    EPISODE_STEPS,
    EPOCH_STEPS,
    HOME_POSE,
    HOME_TIME,
    ActionMap,
    SensorReading,
    make_task,
)


class OpenHandEnv(gym.Env):
    """The simulated hand with one task; `info` carries the reward terms and the raw angle.

    Episodes begin as on the robot, where nothing resets the valve: `reset()` holds the hand
    HOME_TIME s at HOME_POSE (the env node's `home_time`, `home_pose`) and leaves the valve or knob
    where the last episode left it; in `gaiting` the crane draws the apple, lying at a random yaw
    and offset below the hand, into the start grasp, as before every episode of the graph.
    `reset(seed=...)` (and the first reset) restarts the scene: open hand, a random valve angle.
    A gaiting episode terminates on a drop; every episode is truncated after EPISODE_STEPS (by
    the TimeLimit wrapper `gym.make` adds).
    The env's `np_random` drives everything random (start valve angle or apple pose, domain
    randomisation, sensor noise), so a seed fixes the episodes that follow it.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"],
                                           "render_fps": round(1 / CONTROL_DT)}

    def __init__(self, scene: str = "valve", control_dt: float = CONTROL_DT,
                 action_mode: str = "absolute", randomization: Randomization | dict | None = None,
                 render_mode: str | None = None, render_size: tuple[int, int] = (320, 240)):
        if isinstance(randomization, dict):
            randomization = Randomization(**randomization)
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', not {render_mode!r}")
        self.sim = HandSim(scene, randomization)
        self.action_map = ActionMap(mode=action_mode)
        self.task = make_task(scene, self.action_map)
        self.control_dt = control_dt
        self.render_mode = render_mode
        self.render_size = render_size
        self.action_space = gym.spaces.Box(-1.0, 1.0, (4,), np.float32)
        n = self.task.observation_size
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (n,), np.float32)
        self._restarted = False

    def _info(self, reading: SensorReading, terms: dict[str, float] | None = None,
              reason: str = "") -> dict[str, Any]:
        info: dict[str, Any] = dict(terms or {})
        if self.sim.has_valve:
            info["valve_angle"] = reading.valve_angle
        if self.sim.has_object:
            info["object_position"] = reading.object_position
        if reason:
            info["end_reason"] = reason
        return info

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.sim.rng = self.np_random
        if seed is not None or not self._restarted or self.sim.has_object:
            self.sim.reset()
            self._restarted = True
        else:  # the robot's protocol: model parameters redrawn, the hand home, the valve kept
            self.sim.randomizer.apply(self.np_random)
            self.sim.set_goals(np.array(HOME_POSE))
            self.sim.step(HOME_TIME)
        reading = self.sim.read()
        return self.task.reset(reading).astype(np.float32), self._info(reading)

    def step(self, action: np.ndarray):
        goals = self.action_map.goals(action, self.sim.goals())
        self.sim.set_goals(goals)
        self.sim.step(self.control_dt)
        reading = self.sim.read()
        result = self.task.step(reading)
        info = self._info(reading, result.terms, result.reason)
        return (result.observation.astype(np.float32), float(result.reward), result.terminated,
                False, info)

    @property
    def model(self) -> mujoco.MjModel:
        return self.sim.model

    @property
    def data(self) -> mujoco.MjData:
        return self.sim.data

    def get_extra_state(self) -> dict[str, Any]:
        """What besides the MuJoCo integration state and `np_random` an exact continuation
        needs: the task's memory, which actuators are off, the randomised model parameters."""
        return {"task": self.task.state(), "disableactuator": int(self.model.opt.disableactuator),
                "model": self.sim.randomizer.state()}

    def set_extra_state(self, state: dict[str, Any]) -> None:
        """Restore what `get_extra_state` saved (after the MuJoCo state is set)."""
        self.task.set_state(state["task"])
        self.sim.randomizer.restore(state["model"])
        self.sim.restore_actuators(state["disableactuator"])
        self.sim.rng = self.np_random
        mujoco.mj_forward(self.model, self.data)

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        width, height = self.render_size
        return self.sim.render(width, height)

    def close(self) -> None:
        self.sim.close()


def register_envs() -> None:
    """Register the three env ids with Gymnasium (idempotent), the gaiting task's drop rule as
    the termination function of model rollouts (valve and knob never terminate) and the agents'
    settings on these tasks.

    The hand tasks have no published settings besides the paper's robot protocol: epochs of
    EPOCH_STEPS (5 episodes of 50 steps), MPR horizon 2 -> 5; one random epoch, the model refit
    every epoch (model_train_freq 250), target entropy -4 (= -action dim, SAC's default)."""
    for env_id, scene in (("OpenHandValve-v0", "valve"), ("OpenHandKnob-v0", "knob"),
                          ("OpenHandGaiting-v0", "gaiting")):
        if env_id not in gym.registry:
            gym.register(env_id, entry_point=OpenHandEnv, kwargs={"scene": scene},
                         max_episode_steps=EPISODE_STEPS)
    gaiting = make_task("gaiting")
    termination.register("OpenHandGaiting", gaiting.dropped)
    config.register_task("OpenHand", {
        "target_entropy": -4.0, "mbpo_horizon": (1, 1, 1, 1), "random_steps": EPOCH_STEPS,
        "epoch_length": EPOCH_STEPS, "mopac_horizon": (0, 10, 2, 5),
        "mopac_model_train_until_epoch": 1_000_000})


register_envs()
