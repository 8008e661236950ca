"""`python -m mopac_study critic`: a run's critic against the rewards and states it learned from,
per buffer, read from the checkpoint (a run folder's or a snapshot); a folder without one is
refused in one line."""

import subprocess
import sys

import numpy as np
import torch

from mopac_core.trainer import load_agent
from mopac_study import critic

TINY = ["--set", "random_steps=50", "--set", "epoch_length=50", "--set", "model_train_freq=50",
        "--set", "rollout_start_states=64", "--set", "updates_per_step=1",
        "--set", "model.max_epochs=2", "--set", "sac.hidden=(32,32)", "--eval-episodes", "1"]


def _train(run, algo: str, *extra: str) -> None:
    subprocess.run([sys.executable, "-m", "mopac_core", "train", "--env", "InvertedPendulum-v5",
                    "--algo", algo, "--steps", "150", "--out", str(run), *TINY, *extra],
                   check=True, capture_output=True, timeout=600)


def test_nearest_distance_skips_the_point_itself_and_scales_each_dimension():
    reference = torch.tensor([[0.0, 0.0], [2.0, 0.0], [0.0, 10.0]])
    points = torch.tensor([[0.0, 0.0], [1.0, 5.0]])
    scale = torch.tensor([1.0, 10.0])
    # scaled, the reference is (0, 0), (2, 0), (0, 1): (0, 0) itself is skipped, so its nearest
    # is (0, 1) at 1 (unscaled it would be (2, 0)); (1, 5) -> (1, 0.5): nearest (0, 0) or (0, 1)
    distance = critic.nearest_distance(points, reference, scale)
    assert torch.allclose(distance, torch.tensor([1.0, 1.25 ** 0.5]))


def test_action_offset_is_the_distance_from_the_mean_action_in_units_of_a_sample():
    mean, sampled = torch.zeros(1000, 2), torch.randn(1000, 2) * 0.3
    assert critic.action_offset(mean, mean, sampled) == 0.0
    assert abs(critic.action_offset(sampled, mean, sampled) - 1.0) < 1e-6
    assert abs(critic.action_offset(mean + 2.0 * sampled, mean, sampled) - 2.0) < 1e-6
    # a weighted mean of K samples sits nearer the mean action than one sample
    averaged = (torch.randn(1000, 16, 2) * 0.3).mean(1)
    assert critic.action_offset(averaged, mean, sampled) < 0.5


def test_at_bound_is_the_share_of_coordinates_near_minus_or_plus_one():
    actions = torch.tensor([[1.0, -0.97], [0.9, 0.0]])
    assert critic.at_bound(actions) == 0.5
    assert critic.at_bound(actions, margin=0.2) == 0.75
    # the mean of clipped noisy actions about a bound lies inside it
    noisy = (torch.ones(10_000, 1) + 0.5 * torch.randn(10_000, 1)).clamp(-1.0, 1.0)
    assert critic.at_bound(noisy) > 0.4 and critic.at_bound(noisy.mean(0, keepdim=True)) == 0.0
    # the bound itself is inside; the release's clip at +-1.4 leaves some outside
    assert critic.at_bound(torch.tensor([[1.0, -1.2], [1.4, 0.0]]), margin=0.0) == 0.5
    assert critic.at_bound(noisy, margin=0.0) == 0.0


def test_top_rewards_is_the_share_above_the_real_90th_percentile():
    real = torch.arange(100.0)  # 90th percentile 89.1
    assert abs(critic.top_rewards(real, real) - 0.1) < 1e-6
    assert critic.top_rewards(torch.full((7,), 95.0), real) == 1.0
    assert critic.top_rewards(torch.tensor([0.0, 89.0, 90.0, 99.0]), real) == 0.5


def test_soft_returns_are_what_sacs_q_estimates():
    rew, logp = np.ones(3), np.full(3, 0.5)
    # G2 = 1, G1 = 1 + 0.5 (G2 - 0.2 * 0.5), G0 = 1 + 0.5 (G1 - 0.1)
    g = critic.soft_returns(rew, logp, np.array([0.0, 0.0, 1.0]), gamma=0.5, alpha=0.2)
    assert np.allclose(g, [1.675, 1.45, 1.0])
    # nothing is bootstrapped across a terminal step; without the entropy term, discounted returns
    g = critic.soft_returns(rew, logp, np.array([0.0, 1.0, 0.0]), gamma=0.5, alpha=0.2)
    assert np.allclose(g, [1.45, 1.0, 1.0])
    assert np.allclose(critic.soft_returns(rew, logp, np.zeros(3), 0.5, 0.0), [1.75, 1.5, 1.0])


def test_critic_rows_per_buffer_and_the_command_line(tmp_path):
    mbpo, sac = tmp_path / "mbpo", tmp_path / "sac"
    _train(mbpo, "mbpo", "--snapshot-every", "100")
    _train(sac, "sac")
    rows = critic.diagnose(mbpo) + critic.diagnose(sac)
    assert critic.diagnose(mbpo) == rows[:2]  # the same rows for the same seed
    assert [(r["run"], r["buffer"]) for r in rows] == [
        (str(mbpo), "D_env"), (str(mbpo), "D_model"), (str(sac), "D_env")]
    env, model, sac_env = rows
    assert env["size"] == 150 and model["size"] > 0 and env["real_ratio"] == 0.05
    assert sac_env["real_ratio"] == 1.0
    for row in rows:
        values = [row[c] for c in critic.COLUMNS if isinstance(row[c], float)]
        assert all(v == v and abs(v) < 1e6 for v in values), row
    # every real state lies inside the range of the real states; D_env rewards are the env's
    assert env["s'_outside"] == 0.0 and sac_env["s'_outside"] == 0.0
    # InvertedPendulum-v5 pays 1 a step, 0 on the step that falls: |r| = r, gamma 0.99
    assert 0.5 < env["reward_mean"] <= 1.0
    assert abs(env["reward_scale"] - env["reward_mean"] / 0.01) < 1e-3
    assert 0.0 < env["s'_distance"] < 10.0
    # MBPO's D_model holds the policy's own samples (of recent policies): they spread about the
    # current policy's mean action about as its samples do
    assert 0.5 < model["action_offset"] < 2.0
    # InvertedPendulum-v5 ends an episode when the pole falls: 150 real steps hold at least one
    assert 0.0 < env["terminal"] < 0.5 and 0.0 <= model["at_bound"] <= 1.0
    # no env step takes an action outside [-1, 1], nor does MBPO's policy store one
    assert env["beyond_bound"] == 0.0 and model["beyond_bound"] == 0.0
    # no real reward above InvertedPendulum's 1 a step, which is also its 90th percentile (the
    # model predicts some above it)
    assert env["top_rewards"] == 0.0 and 0.0 <= model["top_rewards"] < 1.0
    # a snapshot reads as the run did then
    snapshot = critic.diagnose(mbpo / "checkpoint_100.pt")
    assert snapshot[0]["size"] == 100 and snapshot[0]["run"].endswith("_100.pt")

    out = subprocess.run([sys.executable, "-m", "mopac_study", "critic", str(mbpo)],
                         capture_output=True, text=True, timeout=300, check=True).stdout
    assert out.splitlines()[0].startswith("| run | buffer | size | alpha |")
    assert f"| {mbpo} | D_model |" in out

    # the critic against the soft returns of its policy in the task: InvertedPendulum-v5's
    # policies after 150 steps drop the pole within the time limit, so every step counts
    value = critic.value_error(sac, episodes=3, tail=10)
    loaded = load_agent(sac)  # a caller's loaded checkpoint: the same rows, the same value
    assert value == critic.value_error(sac, episodes=3, tail=10, loaded=loaded)
    assert critic.diagnose(sac, loaded=loaded) == rows[2:]
    assert 3 <= value["states"] < 3000 and 0.0 < value["soft_return"] < 100.0
    assert abs(value["q_error"] - (value["q"] - value["soft_return"])) < 1e-6
    assert value["q_error_ci"] > 0.0 and value["error_std"] > 0.0
    assert abs(value["relative_error"] * value["soft_return"] - value["q_error"]) < 1e-6
    out = subprocess.run([sys.executable, "-m", "mopac_study", "critic", "--value", str(sac)],
                         capture_output=True, text=True, timeout=300, check=True).stdout
    assert "| run | states | alpha | q | soft_return | q_error |" in out

    missing = subprocess.run([sys.executable, "-m", "mopac_study", "critic", str(tmp_path)],
                             capture_output=True, text=True, timeout=300)
    assert missing.returncode == 1 and "no such checkpoint" in missing.stderr
    assert "Traceback" not in missing.stderr
