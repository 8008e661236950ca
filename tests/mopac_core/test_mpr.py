"""Model predictive rollouts on a known model: the optimised sequence beats the samples."""

import pytest
import torch

from mopac_core.ensemble import EnsembleConfig, ProbabilisticEnsemble
from mopac_core.model_rollout import ModelEnv
from mopac_core.mpr import (
    MPRConfig,
    discounted_return,
    importance_weights,
    model_predictive_rollouts,
    optimised_sequence,
)
from mopac_core.networks import TanhGaussianPolicy, ValueNet
from tests.mopac_core.known_models import PointMass, ZeroPolicy


def _zero_value(obs: torch.Tensor) -> torch.Tensor:
    return torch.zeros(len(obs))


@pytest.fixture(autouse=True)
def _seed():
    torch.manual_seed(0)


def test_weights_sum_to_one_and_favour_higher_returns():
    returns = torch.randn(50, 100) * 10
    for lam in (0.1, 1.0, 10.0):
        w = importance_weights(returns, lam)
        torch.testing.assert_close(w.sum(-1), torch.ones(50))
        assert (w >= 0).all()
        best = returns.argmax(-1)
        assert (w.argmax(-1) == best).all()


def test_small_temperature_picks_the_best_sample():
    returns = torch.tensor([[1.0, 3.0, 2.0], [-5.0, -7.0, -6.0]])
    w = importance_weights(returns, 1e-6)
    torch.testing.assert_close(w, torch.tensor([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0]]))


def test_optimised_sequence_beats_the_mean_sample_and_stays_in_bounds():
    model = PointMass(goal=1.0)
    env = ModelEnv(model, model.terminated)
    start = torch.zeros(64, 2)
    cfg = MPRConfig(num_samples=100, noise_std=2.0, temperature=0.05)
    rollout, stats = model_predictive_rollouts(env, ZeroPolicy(), _zero_value, start, 4, 0.99,
                                               cfg)
    assert stats["mpr/return"] > stats["mpr/sample_return"] + 0.5
    assert stats["mpr/improvement"] > 0.5
    assert len(rollout) == 64 * 4  # all H transitions of every optimised sequence are stored
    assert rollout.act.abs().max() <= 1.0  # noise of std 2 was clipped to the env's bounds
    # the first optimised action drives s_0 towards the goal
    first = rollout.obs[:, 0] == 0
    assert rollout.act[first, 0].mean() > 0.5


@pytest.mark.parametrize("feedback", [False, True])
def test_the_optimised_sequence_replayed_is_what_mpr_stores(feedback):
    """`optimised_sequence`'s replay, run through the model from the same start states and
    members with the same random draws, gives exactly the transitions MPR stores, so a check
    that replays it elsewhere (bench/mpr_sweep.py --real) replays what training learns from."""
    model = PointMass(goal=1.0)
    env = ModelEnv(model, model.terminated)
    policy = TanhGaussianPolicy(2, 1, (16,))
    start = torch.randn(40, 2)
    cfg = MPRConfig(num_samples=32, noise_std=0.5, temperature=0.1, feedback=feedback)
    torch.manual_seed(1)
    stored, stats = model_predictive_rollouts(env, policy, _zero_value, start, 3, 0.9, cfg)
    torch.manual_seed(1)
    members = model.random_elites(len(start))
    replay, sample_ret, w = optimised_sequence(env, policy, _zero_value, start, members, 3,
                                               0.9, cfg)
    ret, executed, _ = discounted_return(env, start, members, 3, 0.9, _zero_value, replay)
    assert sample_ret.shape == w.shape == (40, 32)
    torch.testing.assert_close(stored.act, executed.reshape(-1, 1))
    assert stats["mpr/return"] == pytest.approx(ret.mean().item(), abs=1e-6)
    assert stats["mpr/sample_return"] == pytest.approx(sample_ret.mean().item(), abs=1e-6)


def test_release_replay_stores_sample_zero_plus_the_weighted_noise_within_its_wider_clip():
    """The release's sequence (dnandha/mopac's `_rollout_model`): the first sample's noisy
    actions plus the weighted mean of every sample's noise, clipped at +-1.4 like the samples.
    With a zero policy, lambda -> 0 (all weight on the best sample) and the noise redrawn from
    the same seed, it is clip(clip(n^0) + n^best), exactly, and it leaves the env's bounds."""
    model = PointMass(goal=1.0)
    env = ModelEnv(model, model.terminated)
    n, k, horizon = 16, 8, 3
    cfg = MPRConfig(num_samples=k, noise_std=1.0, temperature=1e-8, release_replay=True)
    start = torch.zeros(n, 2)
    torch.manual_seed(3)
    members = model.random_elites(n)
    replay, sample_ret, _ = optimised_sequence(env, ZeroPolicy(), _zero_value, start, members,
                                               horizon, 0.9, cfg)
    torch.manual_seed(3)
    noise = torch.stack([torch.randn(n * k, 1) for _ in range(horizon)]).view(horizon, n, k)
    best = sample_ret.argmax(-1)
    expected = (noise[:, :, 0].clamp(-1.4, 1.4) + noise[:, torch.arange(n), best]).clamp(-1.4, 1.4)
    got = torch.stack([replay(t, start)[:, 0] for t in range(horizon)])
    torch.testing.assert_close(got, expected)
    assert got.abs().max() > 1.0  # outside the env's [-1, 1], as the release stores them
    rollout, _ = model_predictive_rollouts(env, ZeroPolicy(), _zero_value, start, horizon, 0.9,
                                           cfg)
    assert rollout.act.abs().max() <= 1.4
    with pytest.raises(ValueError, match="different replays"):
        optimised_sequence(env, ZeroPolicy(), _zero_value, start, members, horizon, 0.9,
                           MPRConfig(release_replay=True, feedback=True))


class AtBound(ZeroPolicy):
    """pi(s) = 1 for every state: a policy acting at the upper bound."""

    def forward(self, obs, deterministic=False):
        return torch.ones(len(obs), 1), torch.zeros(len(obs))


def test_the_mean_of_clipped_noisy_actions_leaves_the_bound_and_mean_before_clip_keeps_it():
    """A policy at the bound, uniform weights (lambda -> inf): the weighted mean of the executed
    actions clip(1 + n) is E[clip(1 + n)] = 1 - sigma / sqrt(2 pi) = 0.80 at sigma 0.5; the mean
    of the unclipped 1 + n, clipped once, is 1 +- 0.05 (K = 100) clipped: at the bound for about
    half the steps. The samples are executed clipped either way."""
    model = PointMass(goal=10.0)  # no reward difference to select: the weights stay uniform
    env = ModelEnv(model, model.terminated)
    start = torch.zeros(200, 2)
    stored = {}
    for before in (False, True):
        cfg = MPRConfig(num_samples=100, noise_std=0.5, temperature=1e9, mean_before_clip=before)
        torch.manual_seed(2)
        stored[before], _ = model_predictive_rollouts(env, AtBound(), _zero_value, start, 3, 0.9,
                                                      cfg)
    inside = stored[False].act
    assert inside.mean().item() == pytest.approx(1 - 0.5 / (2 * torch.pi) ** 0.5, abs=0.01)
    assert inside.max() < 0.95
    kept = stored[True].act
    assert kept.max() <= 1.0 and kept.min() > 0.8
    assert 0.3 < (kept == 1.0).float().mean().item() < 0.7
    with pytest.raises(ValueError, match="different replays"):
        optimised_sequence(env, AtBound(), _zero_value, start, torch.zeros(200, dtype=torch.long),
                           3, 0.9, MPRConfig(mean_before_clip=True, feedback=True))


def test_lambda_to_zero_reproduces_the_best_sample_return():
    model = PointMass(goal=1.0)
    env = ModelEnv(model, model.terminated)
    cfg = MPRConfig(num_samples=30, noise_std=1.0, temperature=1e-8)
    torch.manual_seed(1)
    _, stats = model_predictive_rollouts(env, ZeroPolicy(), _zero_value, torch.zeros(1, 2), 3,
                                         0.9, cfg)
    torch.manual_seed(1)  # the same noise again: the samples' returns, computed directly
    members = torch.zeros(30, dtype=torch.long)
    ret, _, _ = discounted_return(
        env, torch.zeros(30, 2), members, 3, 0.9, _zero_value,
        lambda t, obs: (torch.randn(len(obs), 1)).clamp(-1, 1))
    assert stats["mpr/return"] == pytest.approx(ret.max().item(), abs=1e-5)


def test_terminated_samples_get_no_reward_and_no_value_after_termination():
    model = PointMass(goal=0.0, terminal_above=0.2)
    env = ModelEnv(model, model.terminated)

    def value(obs):  # a large terminal value that must not be added to terminated samples
        return torch.full((len(obs),), 100.0)

    ones = torch.ones(3, 4, 1)  # a = 1 every step: s_0 = 0.5 > 0.2 terminates at step 0
    ret, _, _steps = discounted_return(env, torch.zeros(4, 2), torch.zeros(4, dtype=torch.long),
                                      3, 0.5, value, lambda t, obs: ones[t])
    torch.testing.assert_close(ret, torch.full((4,), -0.5))  # only r_0, no later r, no V
    zeros = torch.zeros(3, 4, 1)
    ret, _, _ = discounted_return(env, torch.zeros(4, 2), torch.zeros(4, dtype=torch.long), 3,
                                  0.5, value, lambda t, obs: zeros[t])
    torch.testing.assert_close(ret, torch.full((4,), 0.125 * 100.0))  # alive: gamma^H V
    # the optimised replay stores transitions only up to the termination
    cfg = MPRConfig(num_samples=8, noise_std=0.01, temperature=1.0)

    class Forward(ZeroPolicy):
        def forward(self, obs, deterministic=False):
            return torch.ones(len(obs), 1), torch.zeros(len(obs))

    rollout, _ = model_predictive_rollouts(env, Forward(), value, torch.zeros(5, 2), 3, 0.5, cfg)
    assert len(rollout) == 5 and bool(rollout.done.all())


def test_relative_temperature_does_not_depend_on_the_reward_scale():
    returns = torch.randn(20, 50)
    relative = importance_weights(returns, 0.3, relative=True)
    torch.testing.assert_close(importance_weights(100.0 * returns + 7.0, 0.3, relative=True),
                               relative)
    # in return units the same lambda is near uniform for small rewards, argmax for large ones
    assert importance_weights(0.01 * returns, 0.3).amax(-1).max() < 0.05
    assert importance_weights(100.0 * returns, 0.3).amax(-1).min() > 0.95
    torch.testing.assert_close(importance_weights(torch.ones(2, 5), 0.3, relative=True),
                               torch.full((2, 5), 0.2))  # equal returns: uniform


def test_mean_model_replays_exactly_what_the_weights_ranked():
    """With the model's sampling noise on, the replayed best sample is not the sample that won
    (another noise draw); with `mean_model` it is, so the replay's return is the best one."""
    model = ProbabilisticEnsemble(2, 1, EnsembleConfig(hidden=32, members=4, elites=2))
    env = ModelEnv(model, lambda obs: torch.zeros(len(obs), dtype=torch.bool))
    start, k, horizon = torch.randn(6, 2), 16, 3

    def best_sample_and_mpr(mean_model: bool) -> tuple[float, float]:
        cfg = MPRConfig(num_samples=k, noise_std=0.5, temperature=0.0, mean_model=mean_model)
        torch.manual_seed(3)
        _, stats = model_predictive_rollouts(env, ZeroPolicy(), _zero_value, start, horizon,
                                             0.9, cfg)
        torch.manual_seed(3)  # the same member draws and action noise, computed directly
        members = model.random_elites(len(start)).repeat_interleave(k)
        ret, _, _ = discounted_return(
            env, start.repeat_interleave(k, 0), members, horizon, 0.9, _zero_value,
            lambda t, obs: (0.5 * torch.randn(len(obs), 1)).clamp(-1, 1), mean_model)
        return ret.view(len(start), k).amax(-1).mean().item(), stats["mpr/return"]

    best, replayed = best_sample_and_mpr(mean_model=True)
    assert replayed == pytest.approx(best, abs=1e-5)
    best, replayed = best_sample_and_mpr(mean_model=False)
    assert abs(replayed - best) > 1e-3


def test_bf16_rollouts_store_float32_and_agree_with_float32():
    torch.manual_seed(0)
    model = ProbabilisticEnsemble(3, 2, EnsembleConfig(hidden=64, members=4, elites=2))
    env = ModelEnv(model, lambda obs: torch.zeros(len(obs), dtype=torch.bool))
    policy, value = TanhGaussianPolicy(3, 2, (64, 64)), ValueNet(3, (64, 64))
    start = torch.randn(400, 3)
    results = {}
    for bf16 in (False, True):
        torch.manual_seed(1)
        cfg = MPRConfig(num_samples=20, noise_std=0.3, bf16=bf16, chunk=100)
        results[bf16] = model_predictive_rollouts(env, policy, value, start, 3, 0.99, cfg)
    (ref, ref_stats), (low, low_stats) = results[False], results[True]
    for field in ("obs", "act", "rew", "next_obs", "done"):
        assert getattr(low, field).dtype == torch.float32
    assert len(low) == len(ref) == 400 * 3 and low.act.abs().max() <= 1.0
    spread = ref.rew.std().item()
    for key in ("mpr/return", "mpr/sample_return"):
        assert abs(low_stats[key] - ref_stats[key]) < 0.01 * spread


def test_mpr_off_stores_the_policys_own_rollout_from_the_same_start_states():
    """`enabled=False`: the same start states, horizon and member per start state, the policy's
    actions replayed without samples, noise or weights; on the point mass with the zero policy
    every stored action is 0 and the return is that of standing still, below MPR's."""
    model = PointMass(goal=1.0)
    env = ModelEnv(model, model.terminated)
    start = torch.zeros(64, 2)
    on = MPRConfig(num_samples=100, noise_std=2.0, temperature=0.05)
    off = MPRConfig(enabled=False, num_samples=100, noise_std=2.0, temperature=0.05)
    rollout_on, stats_on = model_predictive_rollouts(env, ZeroPolicy(), _zero_value, start, 4,
                                                     0.99, on)
    rollout_off, stats_off = model_predictive_rollouts(env, ZeroPolicy(), _zero_value, start, 4,
                                                       0.99, off)
    assert len(rollout_off) == len(rollout_on) == 64 * 4
    assert rollout_off.act.abs().max() == 0.0
    torch.testing.assert_close(rollout_off.obs[:64], start)
    assert set(stats_off) == {"mpr/return"}
    assert stats_off["mpr/return"] < stats_on["mpr/return"] - 0.5


@pytest.mark.parametrize("feedback", [False, True])
def test_improvement_splits_into_selection_gain_and_replay_loss(feedback):
    """improvement = selection gain (>= 0) + replay loss; at lambda -> 0 on a deterministic
    model the replay reproduces the winning sample, open loop or closed loop around a
    state-dependent policy, so nothing is lost."""
    model = PointMass(goal=1.0)
    env = ModelEnv(model, model.terminated)
    policy = TanhGaussianPolicy(2, 1, (16,))
    start = torch.randn(32, 2)
    for lam in (1.0, 0.0):
        cfg = MPRConfig(num_samples=64, noise_std=0.5, temperature=lam, feedback=feedback)
        _, stats = model_predictive_rollouts(env, policy, _zero_value, start, 4, 0.9, cfg)
        assert stats["mpr/selection_gain"] >= 0
        assert stats["mpr/improvement"] == pytest.approx(
            stats["mpr/selection_gain"] + stats["mpr/replay_loss"], abs=1e-5)
    assert stats["mpr/replay_loss"] == pytest.approx(0.0, abs=1e-5)
