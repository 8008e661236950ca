"""The probabilistic ensemble learns a nonlinear system, picks elites, stays bounded."""

import numpy as np
import torch

from mopac_core.ensemble import EnsembleConfig, ProbabilisticEnsemble


def _system(n: int, rng: np.random.Generator):
    """s' = s + 0.2 [sin(3 s_1), s_0 a], r = cos(2 s_0) a + noise."""
    obs = rng.uniform(-1, 1, (n, 2)).astype(np.float32)
    act = rng.uniform(-1, 1, (n, 1)).astype(np.float32)
    delta = 0.2 * np.stack([np.sin(3 * obs[:, 1]), obs[:, 0] * act[:, 0]], 1)
    next_obs = obs + delta + rng.normal(0, 0.01, obs.shape).astype(np.float32)
    rew = (np.cos(2 * obs[:, 0]) * act[:, 0]).astype(np.float32)
    return obs, act, rew, next_obs.astype(np.float32)


def _small(**kw) -> EnsembleConfig:
    return EnsembleConfig(hidden=64, **{"max_epochs": 300, **kw})


def test_fits_a_nonlinear_system_better_than_a_linear_fit():
    rng = np.random.default_rng(0)
    torch.manual_seed(0)
    train, test = _system(2000, rng), _system(1000, rng)
    model = ProbabilisticEnsemble(2, 1, _small())
    metrics = model.fit(*train, rng)
    assert metrics["model/epochs"] >= 5 and np.isfinite(metrics["model/holdout_mse"])

    obs, act, rew, next_obs = test
    target = np.concatenate([rew[:, None], next_obs - obs], 1)
    members = model.random_elites(len(obs))
    pred_r, pred_next = model.step(torch.tensor(obs), torch.tensor(act), members,
                                   deterministic=True)
    pred = np.concatenate([pred_r.numpy()[:, None], (pred_next - torch.tensor(obs)).numpy()], 1)
    mse_model = ((pred - target) ** 2).mean()

    x = np.concatenate([train[0], train[1], np.ones((len(train[0]), 1))], 1)
    y = np.concatenate([train[2][:, None], train[3] - train[0]], 1)
    coef, *_ = np.linalg.lstsq(x, y, rcond=None)
    mse_linear = ((np.concatenate([obs, act, np.ones((len(obs), 1))], 1) @ coef - target) ** 2
                  ).mean()
    assert mse_model < 0.25 * mse_linear, (mse_model, mse_linear)


def test_elites_are_the_members_with_lowest_holdout_error():
    rng = np.random.default_rng(1)
    torch.manual_seed(1)
    obs, act, rew, next_obs = _system(600, rng)
    model = ProbabilisticEnsemble(2, 1, _small(members=5, elites=3))
    model.fit(obs, act, rew, next_obs, rng)
    with torch.no_grad():  # ruin members 0 and 3: they must not stay elites
        for layer in model.layers:
            layer.weight[[0, 3]] += torch.randn_like(layer.weight[[0, 3]])
    x = torch.tensor(np.concatenate([obs, act], 1))
    y = torch.tensor(np.concatenate([rew[:, None], next_obs - obs], 1))
    model.select_elites(x, y)
    assert set(model.elites.tolist()).isdisjoint({0, 3})
    assert len(set(model.elites.tolist())) == 3
    assert set(model.random_elites(200).tolist()) <= set(model.elites.tolist())
    assert model.holdout_size(1000) == 200 and model.holdout_size(100_000) == 5000


def test_each_sample_is_propagated_by_its_own_member_only():
    torch.manual_seed(2)
    model = ProbabilisticEnsemble(3, 2, _small())
    obs, act = torch.randn(50, 3), torch.randn(50, 2)
    members = torch.randint(0, 7, (50,))
    rew, next_obs = model.step(obs, act, members, deterministic=True)
    mean, _ = model.predict(obs, act)  # every member on every row
    rows = torch.arange(50)
    torch.testing.assert_close(rew, mean[members, rows, 0], rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(next_obs, obs + mean[members, rows, 1:], rtol=1e-4, atol=1e-5)


def test_log_variance_stays_bounded_and_extreme_inputs_give_no_nan():
    rng = np.random.default_rng(3)
    torch.manual_seed(3)
    obs, act, rew, next_obs = _system(500, rng)
    model = ProbabilisticEnsemble(2, 1, _small(max_epochs=20))
    model.fit(obs, act, rew, next_obs, rng)
    extreme = torch.tensor([[1e6, -1e6], [1e30, 0.0], [-3e38, 3e38]])
    x = torch.cat([extreme, torch.full((3, 1), 1e9)], -1).expand(7, -1, -1)
    mean, logvar = model(x)
    assert torch.isfinite(mean).all() and torch.isfinite(logvar).all()
    assert (logvar <= model.max_logvar + 1e-5).all() and (logvar >= model.min_logvar - 1e-5).all()
    assert torch.isfinite(model.max_logvar).all() and (model.max_logvar > model.min_logvar).all()
    rew_pred, _next_pred = model.step(extreme, torch.full((3, 1), 1e9), model.random_elites(3))
    assert torch.isfinite(rew_pred).all()


def test_inference_in_row_chunks_equals_one_pass():
    torch.manual_seed(0)
    model = ProbabilisticEnsemble(3, 2, _small(members=4, elites=2, inference_rows=16))
    x = torch.randn(4, 100, 5)  # 100 rows per member: 7 chunks, the last one short
    mean, logvar = model(x)  # gradients on: one pass
    with torch.no_grad():
        chunked_mean, chunked_logvar = model(x)
        members = torch.tensor([3, 1])
        sub_mean, _ = model(x[members], members)
    torch.testing.assert_close(chunked_mean, mean.detach())
    torch.testing.assert_close(chunked_logvar, logvar.detach())
    torch.testing.assert_close(sub_mean, mean.detach()[members])


def _shifted(n: int, rng: np.random.Generator):
    """The same system in a region the first fit never saw (s_0 in [2, 3]), with its reward
    flipped: a warm-started model predicts it badly."""
    obs, act, rew, next_obs = _system(n, rng)
    obs[:, 0] += 2.5
    next_obs[:, 0] += 2.5
    return obs, act, -rew, next_obs


def test_a_refit_always_trains_every_member_on_the_newest_data():
    """MBPO's refit: the best holdout score is reset at the start of every fit, so a warm model
    whose (mostly old) holdout would not improve by 1 % is still moved to the new data; the old
    rule kept all members unchanged here."""
    rng = np.random.default_rng(0)
    torch.manual_seed(0)
    old = _system(1500, rng)
    model = ProbabilisticEnsemble(2, 1, _small(max_epochs=100))
    model.fit(*old, rng)
    new = _shifted(75, rng)  # 5 % new data
    before = [layer.weight.detach().clone() for layer in model.layers]
    error_before = model.prediction_mse(*new)
    data = [np.concatenate([a, b]) for a, b in zip(old, new, strict=True)]
    model.fit(*data, rng)
    changed = [(layer.weight.detach() - w).flatten(1).abs().amax(1) > 0
               for layer, w in zip(model.layers, before, strict=True)]
    assert torch.stack(changed).all(0).all(), "a member kept its old weights"
    assert model.prediction_mse(*new) < 0.5 * error_before


def test_members_train_on_their_own_bootstrap_resamples():
    """Each member sees its own resample (with repeats) of the training split. Two members with
    the same initial weights, trained with one full batch per epoch, would stay identical on
    shuffles of the same data; on bootstrap resamples they differ."""
    rng = np.random.default_rng(0)
    torch.manual_seed(0)
    model = ProbabilisticEnsemble(2, 1, _small(members=2, elites=1, max_epochs=3, patience=100,
                                               batch_size=1000))
    with torch.no_grad():  # the same initial weights for both members
        for layer in model.layers:
            layer.weight[1] = layer.weight[0]
            layer.bias[1] = layer.bias[0]
    model.fit(*_system(500, rng), rng)
    w = model.layers[0].weight.detach()
    assert not torch.allclose(w[0], w[1])
