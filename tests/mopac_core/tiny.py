"""Tiny agent settings so every agent trains in seconds in tests."""

from mopac_core.config import AgentConfig, preset


def tiny_config(env_id: str, algo: str, **overrides) -> AgentConfig:
    settings = {"random_steps": 100, "updates_per_step": 1, "epoch_length": 100,
                "model_train_freq": 50, "rollout_start_states": 64, **overrides}
    cfg = preset(env_id, algo, **settings)
    cfg.sac.hidden = (32, 32)
    cfg.sac.batch_size = 32
    cfg.model.hidden, cfg.model.max_epochs, cfg.model.batch_size = 32, 3, 64
    cfg.mpr.num_samples = 8
    cfg.mppi.num_samples, cfg.mppi.iterations = 16, 1
    return cfg
