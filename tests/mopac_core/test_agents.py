"""Every agent honours the interface: warm-up, bounded actions, training that changes it."""

import numpy as np
import pytest
import torch

from mopac_core.agents import make_agent
from mopac_core.config import ALGOS, preset, rollout_horizon
from mopac_core.envs import make_env
from mopac_core.model_rollout import Rollout
from mopac_core.termination import termination_fn
from tests.mopac_core.tiny import tiny_config

ENV = "InvertedPendulum-v5"


@pytest.mark.parametrize("algo", ALGOS)
def test_agent_acts_in_bounds_and_trains(algo):
    env = make_env(ENV)
    agent = make_agent(4, 1, tiny_config(ENV, algo), termination_fn(ENV), seed=0)
    obs, _ = env.reset(seed=0)
    metrics = {}
    for _ in range(160):
        action = agent.act(obs)
        assert action.shape == (1,) and np.all(np.abs(action) <= 1.0)
        next_obs, r, term, trunc, _ = env.step(action)
        agent.observe(obs, action, r, next_obs, term)
        metrics.update(agent.train())
        obs = next_obs if not (term or trunc) else env.reset()[0]
    assert agent.env_steps == 160
    if algo != "mbrl":
        assert agent.updates == 60 and np.isfinite(metrics["sac/q_loss"])
    if algo in ("mopac", "mbpo", "mbrl"):
        assert np.isfinite(metrics["model/holdout_mse"])
    if algo in ("mopac", "mbpo"):
        assert len(agent.model_buffer) > 0
        assert np.all(np.abs(agent.model_buffer.act[: len(agent.model_buffer)]) <= 1.0)
    if algo == "mopac":
        assert "mpr/improvement" in metrics
    deterministic = [agent.act(obs, deterministic=True) for _ in range(2)]
    if algo != "mbrl":
        np.testing.assert_array_equal(*deterministic)


def test_warm_up_acts_uniformly_at_random():
    agent = make_agent(4, 2, tiny_config(ENV, "sac", random_steps=1000), termination_fn(ENV))
    actions = np.array([agent.act(np.zeros(4)) for _ in range(2000)])
    assert abs(actions.mean()) < 0.05 and actions.min() < -0.95 and actions.max() > 0.95
    assert agent.train() == {}


def test_horizon_schedule_anneals_linearly_and_rounds_down_as_mbpo():
    assert [rollout_horizon((0, 10, 2, 5), e) for e in (0, 5, 7, 10, 50)] == [2, 3, 4, 5, 5]
    assert rollout_horizon((1, 1, 5, 5), 0) == 5
    assert [rollout_horizon((20, 150, 1, 15), e) for e in (20, 29, 30, 150)] == [1, 1, 2, 15]


def test_schedules_count_epochs_from_the_end_of_the_warm_up():
    """MBPO's and the MoPAC release's epoch 0 starts after the random steps: with 100 random
    steps and 100-step epochs, the horizon of (0, 2, 1, 3) is 1 at 150 env steps, 2 at 250."""
    cfg = tiny_config(ENV, "mbpo", rollout_horizon=(0, 2, 1, 3))
    agent = make_agent(4, 1, cfg, termination_fn(ENV))
    horizons = {}
    for step in range(1, 401):
        agent.observe(np.zeros(4), np.zeros(1), 0.0, np.zeros(4), False)
        horizons[step] = agent.horizon
    assert [horizons[s] for s in (150, 199, 200, 250, 300, 400)] == [1, 1, 2, 2, 3, 3]


def test_real_ratio_follows_its_schedule_and_two_settings_are_refused():
    cfg = preset("HalfCheetah-v5", "mopac")
    assert cfg.real_ratio is None and cfg.real_ratio_schedule == (0, 70, 0.2, 0.8)
    agent = make_agent(17, 6, cfg, termination_fn("HalfCheetah-v5"))
    agent.env_steps = cfg.random_steps + 35 * cfg.epoch_length
    assert agent.real_ratio == pytest.approx(0.5)
    with pytest.raises(ValueError, match="exactly one of real_ratio"):
        make_agent(17, 6, preset("HalfCheetah-v5", "mopac", real_ratio=0.5),
                   termination_fn("HalfCheetah-v5"))


def test_epoch_training_equals_many_step_calls_in_gradient_steps():
    """The ROS learner trains once per epoch: train() after N observations does N * G updates."""
    agent = make_agent(4, 1, tiny_config(ENV, "mopac"), termination_fn(ENV))
    rng = np.random.default_rng(0)
    for _ in range(250):
        o = rng.normal(size=4)
        agent.observe(o, rng.uniform(-1, 1, 1), 1.0, o + 0.01, False)
    torch.manual_seed(0)
    agent.train()
    assert agent.updates == 150  # 250 observed - 100 random warm-up steps, G = 1


def test_model_buffer_keeps_the_rounds_of_the_last_retained_epochs():
    """D_model holds model_retain_epochs epochs of rollouts while the horizon grows (MBPO's
    schedule), not as many as a buffer sized for the longest horizon would; and so after a
    checkpoint round trip."""
    cfg = tiny_config(ENV, "mbpo", rollout_horizon=(0, 4, 1, 5), model_retain_epochs=1)
    agent = make_agent(4, 1, cfg, termination_fn(ENV), seed=0)
    rng = np.random.default_rng(0)
    for _ in range(4):  # epochs of 100 steps, 2 rollout rounds each
        for _ in range(100):
            o = rng.normal(size=4) * 0.05
            agent.observe(o, rng.uniform(-1, 1, 1), 1.0, o * 0.9, False)
        agent.train()
    assert len(agent.round_sizes) == agent.retained_rounds == 2
    assert len(agent.model_buffer) == sum(agent.round_sizes) > 0
    assert len(agent.model_buffer) < agent.model_buffer.capacity
    newest = agent.model_buffer.all().obs[-agent.round_sizes[-1]:]
    resumed = make_agent(4, 1, cfg, termination_fn(ENV), seed=0)
    resumed.parts().load_state_dict(agent.parts().state_dict())
    assert resumed.round_sizes == agent.round_sizes
    np.testing.assert_array_equal(resumed.model_buffer.all().obs[-len(newest):], newest)


def _round(n: int, tag: int) -> Rollout:
    """n model transitions of 4-d states whose reward is `tag` (which round they came from)."""
    return Rollout(torch.zeros(n, 4), torch.zeros(n, 1), torch.full((n,), float(tag)),
                   torch.zeros(n, 4), torch.zeros(n))


@pytest.mark.parametrize("retain", [1, 2])
@pytest.mark.parametrize(("env_id", "algo"), [("OpenHandValve-v0", "mopac"),
                                              ("OpenHandValve-v0", "mbpo"),
                                              ("Hopper-v5", "mopac"), ("Hopper-v5", "mbpo")])
def test_model_buffer_holds_exactly_the_newest_rounds(env_id, algo, retain):
    """Over every horizon of the preset's schedule, rounds that fill the buffer to capacity and
    wrap around, and rounds cut short by terminations: D_model is always the newest
    `retained_rounds` rounds, each whole (the old code subtracted overwritten rounds twice)."""
    n = 40  # start states per round; the preset's horizons and rounds per epoch
    cfg = preset(env_id, algo, rollout_start_states=n, model_retain_epochs=retain)
    agent = make_agent(4, 1, cfg, termination_fn(env_id), seed=0)
    low, high = sorted(cfg.rollout_horizon[2:])
    horizons = [*range(low, high + 1), high, high, max(1, high - 1)]
    sizes = [n * h - (3 if i % 3 == 2 else 0) for i, h in enumerate(horizons * 3)]
    for tag, size in enumerate(sizes):
        agent._store_round(_round(size, tag))
        kept = sizes[max(0, tag + 1 - agent.retained_rounds):tag + 1]
        assert agent.round_sizes == kept
        rewards = agent.model_buffer.all().rew.numpy()
        expected = np.concatenate([np.full(k, t) for t, k in zip(
            range(tag + 1 - len(kept), tag + 1), kept, strict=True)])
        np.testing.assert_array_equal(rewards, expected)


def test_an_empty_rollout_round_is_an_error():
    agent = make_agent(4, 1, tiny_config(ENV, "mopac"), termination_fn(ENV), seed=0)
    with pytest.raises(RuntimeError, match="no model transitions"):
        agent._store_round(_round(0, 0))
