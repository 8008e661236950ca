"""Save, resume, and continue exactly like an uninterrupted run, for every agent."""

import csv

import pytest
import torch

from mopac_core.config import ALGOS
from mopac_core.trainer import TrainConfig, Trainer
from tests.mopac_core.tiny import tiny_config

ENV = "Hopper-v5"  # terminates, so episodes end at different steps in both runs


def _rows(run) -> list[dict]:
    with (run / "progress.csv").open() as f:
        return [{k: v for k, v in r.items() if not k.startswith("time/")}
                for r in csv.DictReader(f)]


def _weights(trainer: Trainer) -> list[torch.Tensor]:
    agent = trainer.agent
    nets = [agent.model] if hasattr(agent, "model") else []
    nets += [agent.sac.policy, agent.sac.q, agent.sac.v_target] if hasattr(agent, "sac") else []
    return [p.detach().clone() for net in nets for p in net.state_dict().values()]


@pytest.mark.parametrize("algo", ALGOS)
def test_resumed_run_continues_identically(algo, tmp_path):
    def config(out):
        return TrainConfig(env=ENV, algo=algo, steps=300, seed=3, out=str(out), eval_episodes=1)

    whole = Trainer(config(tmp_path / "whole"), tiny_config(ENV, algo), quiet=True)
    whole.run()

    first = Trainer(config(tmp_path / "split"), tiny_config(ENV, algo), quiet=True)
    first.cfg.steps = 200  # stops at an epoch end, mid-episode; a checkpoint is written there
    first.run()
    del first
    resumed = Trainer.resume(tmp_path / "split", steps=300, quiet=True)
    assert resumed.agent.env_steps == 200
    resumed.run()

    assert _rows(tmp_path / "whole") == _rows(tmp_path / "split")
    for a, b in zip(_weights(whole), _weights(resumed), strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=0)
    assert len(whole.agent.env_buffer) == len(resumed.agent.env_buffer) == 300
