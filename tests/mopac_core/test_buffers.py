"""Replay buffers: ring overwrite, uniform sampling, D_env/D_model mixing, state round trip."""

import numpy as np
import pytest

from mopac_core.buffers import ReplayBuffer, sample_mixed


def _fill(buf: ReplayBuffer, start: int, n: int) -> None:
    for i in range(start, start + n):
        buf.add(np.full(2, i), np.full(1, i), float(i), np.full(2, i + 1), i % 2 == 0)


def test_ring_buffer_keeps_the_newest_transitions():
    buf = ReplayBuffer(2, 1, capacity=5)
    _fill(buf, 0, 8)
    assert len(buf) == 5
    assert buf.all().rew.tolist() == [3, 4, 5, 6, 7]  # oldest first
    buf.add(np.zeros((12, 2)), np.zeros((12, 1)), np.arange(12), np.zeros((12, 2)),
            np.zeros(12))  # a batch bigger than the capacity keeps its last 5
    assert buf.all().rew.tolist() == [7, 8, 9, 10, 11]


def test_mixed_batches_take_real_ratio_from_the_env_buffer():
    env, model = ReplayBuffer(2, 1, 100), ReplayBuffer(2, 1, 100)
    _fill(env, 0, 50)
    model.add(np.zeros((50, 2)), np.zeros((50, 1)), np.full(50, -1.0), np.zeros((50, 2)),
              np.zeros(50))
    batch = sample_mixed(env, model, 200, 0.8, np.random.default_rng(0))
    assert len(batch.rew) == 200 and int((batch.rew >= 0).sum()) == 160


def test_mixed_batches_refuse_an_empty_model_buffer():
    """No silent fallback to real-only batches (that would make MoPAC and MBPO into SAC)."""
    env, empty = ReplayBuffer(2, 1, 100), ReplayBuffer(2, 1, 10)
    _fill(env, 0, 50)
    with pytest.raises(RuntimeError, match="D_model is empty"):
        sample_mixed(env, empty, 64, 0.05, np.random.default_rng(0))
    assert len(sample_mixed(env, empty, 64, 1.0, np.random.default_rng(0)).rew) == 64


def test_state_dict_round_trip():
    buf = ReplayBuffer(2, 1, 7)
    _fill(buf, 0, 10)
    copy = ReplayBuffer(2, 1, 7)
    copy.load_state_dict(buf.state_dict())
    for a, b in zip(buf.all(), copy.all(), strict=True):
        assert a.tolist() == b.tolist()
    _fill(buf, 10, 3)
    _fill(copy, 10, 3)
    assert buf.all().rew.tolist() == copy.all().rew.tolist()


def test_dropping_the_oldest_leaves_only_the_newest_to_sample_and_save():
    buf = ReplayBuffer(2, 1, 6)
    _fill(buf, 0, 8)  # wrapped: holds 2..7
    buf.drop_oldest(3)
    assert len(buf) == 3 and buf.all().rew.tolist() == [5, 6, 7]
    assert set(buf.sample(200, np.random.default_rng(0)).rew.tolist()) == {5, 6, 7}
    _fill(buf, 8, 2)
    copy = ReplayBuffer(2, 1, 6)
    copy.load_state_dict(buf.state_dict())
    assert copy.all().rew.tolist() == buf.all().rew.tolist() == [5, 6, 7, 8, 9]
    _fill(buf, 10, 4)
    _fill(copy, 10, 4)
    assert copy.all().rew.tolist() == buf.all().rew.tolist() == [8, 9, 10, 11, 12, 13]
    buf.drop_oldest(10)
    assert len(buf) == 0
