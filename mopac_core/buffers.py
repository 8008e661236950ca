"""Replay buffers: preallocated ring buffers of transitions, sampled uniformly."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch


class Batch(NamedTuple):
    """A batch of transitions as float32 tensors: obs [B, o], act [B, a], rew [B],
    next_obs [B, o], done [B] (1.0 where the transition terminated)."""

    obs: torch.Tensor
    act: torch.Tensor
    rew: torch.Tensor
    next_obs: torch.Tensor
    done: torch.Tensor


class ReplayBuffer:
    """Ring buffer of (s, a, r, s', terminated); the oldest transitions are overwritten (or
    dropped) first. The stored transitions are the `size` slots ending before `pos`."""

    FIELDS = ("obs", "act", "rew", "next_obs", "done")

    def __init__(self, obs_dim: int, act_dim: int, capacity: int):
        self.capacity = int(capacity)
        self.obs = np.zeros((capacity, obs_dim), np.float32)
        self.act = np.zeros((capacity, act_dim), np.float32)
        self.rew = np.zeros(capacity, np.float32)
        self.next_obs = np.zeros((capacity, obs_dim), np.float32)
        self.done = np.zeros(capacity, np.float32)
        self.size = 0
        self.pos = 0

    def __len__(self) -> int:
        return self.size

    def add(self, obs, act, rew, next_obs, done) -> None:
        """Add one transition or a batch (leading dimension N)."""
        obs = np.asarray(obs, np.float32)
        if obs.ndim == 1:
            obs, act, next_obs = obs[None], np.asarray(act)[None], np.asarray(next_obs)[None]
            rew, done = np.atleast_1d(rew), np.atleast_1d(done)
        n = len(obs)
        if n > self.capacity:  # keep the newest
            obs, act, rew, next_obs, done = (x[-self.capacity:] for x in (obs, act, rew, next_obs,
                                                                          done))
            n = self.capacity
        idx = (self.pos + np.arange(n)) % self.capacity
        self.obs[idx], self.act[idx], self.rew[idx] = obs, act, rew
        self.next_obs[idx], self.done[idx] = next_obs, done
        self.pos = int((self.pos + n) % self.capacity)
        self.size = min(self.size + n, self.capacity)

    def drop_oldest(self, n: int) -> None:
        """Forget the n oldest transitions (all of them if n >= len)."""
        self.size = max(0, self.size - int(n))

    def _slots(self, k: np.ndarray) -> np.ndarray:
        """Slots of the k-th oldest stored transitions."""
        return (self.pos - self.size + k) % self.capacity

    def sample(self, batch_size: int, rng: np.random.Generator) -> Batch:
        return self.batch(self._slots(rng.integers(0, self.size, batch_size)))

    def batch(self, idx: np.ndarray) -> Batch:
        """The transitions in slots idx, as tensors on the default device (mopac_core.device)."""
        return Batch(*(torch.as_tensor(getattr(self, f)[idx]) for f in self.FIELDS))

    def all(self) -> Batch:
        """Every stored transition, oldest first."""
        return self.batch(self._slots(np.arange(self.size)))

    def state_dict(self) -> dict[str, torch.Tensor]:
        """The stored transitions oldest first: a [size, ...] tensor per field of `Batch`."""
        return self.all()._asdict()

    def load_state_dict(self, state: dict[str, torch.Tensor]) -> None:
        """Hold exactly the transitions of `state` (a `state_dict`), in slots 0..size-1."""
        self.size = self.pos = 0
        self.add(*(state[f].numpy() for f in self.FIELDS))


def sample_mixed(env_buffer: ReplayBuffer, model_buffer: ReplayBuffer, batch_size: int,
                 real_ratio: float, rng: np.random.Generator) -> Batch:
    """A batch with round(real_ratio * batch_size) transitions from D_env, the rest from D_model.

    Raises RuntimeError when the batch needs model transitions and D_model is empty: serving a
    real-only batch instead would silently turn MoPAC or MBPO into SAC."""
    n_env = round(real_ratio * batch_size)
    if n_env < batch_size and len(model_buffer) == 0:
        raise RuntimeError(f"D_model is empty but real_ratio {real_ratio} needs "
                           f"{batch_size - n_env} model transitions per batch")
    env = env_buffer.sample(n_env, rng)
    if n_env == batch_size:
        return env
    model = model_buffer.sample(batch_size - n_env, rng)
    return Batch(*(torch.cat([a, b]) for a, b in zip(env, model)))
