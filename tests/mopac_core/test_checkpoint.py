"""Save, resume, and continue exactly like an uninterrupted run, for every agent; loading runs
no code from the file and refuses damaged, old and foreign checkpoints with one clear line."""

import csv
import pickle
import struct
import zipfile

import numpy as np
import pytest
import torch

from mopac_core import checkpoint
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


class _Payload:
    """Unpickling it opens (creates) `marker`: what a malicious checkpoint could do instead."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return open, (self.marker, "w")


def test_a_pickled_payload_in_a_checkpoint_is_refused_and_never_run(tmp_path):
    marker = tmp_path / "marker"
    pickle.loads(pickle.dumps(_Payload(marker))).close()  # the payload works when unpickled
    assert marker.exists()
    marker.unlink()
    path = tmp_path / "checkpoint.pt"
    torch.save({"version": checkpoint.VERSION, "agent": {"env_steps": 3, "x": _Payload(marker)}},
               path)
    with pytest.raises(checkpoint.CheckpointError) as refused:
        checkpoint.load(tmp_path)
    assert not marker.exists(), "loading the checkpoint ran code"
    message = str(refused.value)
    assert message.startswith(f"{path}: refused") and "(io.open)" in message
    assert "\n" not in message


def test_an_old_format_checkpoint_with_pickled_numpy_is_refused(tmp_path):
    torch.save({"version": 1, "agent": {"env_buffer": {"obs": np.zeros((3, 2), np.float32)}}},
               tmp_path / "checkpoint.pt")
    with pytest.raises(checkpoint.CheckpointError, match=r"old-format checkpoint.*numpy"):
        checkpoint.load(tmp_path)


def test_a_checkpoint_of_the_previous_layout_is_refused_in_one_line(tmp_path):
    torch.save({"version": 2, "train_config": {}, "agent_config": {}, "agent": {}},
               tmp_path / "checkpoint.pt")
    with pytest.raises(checkpoint.CheckpointError) as refused:
        Trainer.resume(tmp_path)
    assert str(refused.value) == (
        f"{tmp_path / 'checkpoint.pt'}: checkpoint version 2, this code reads version 3 only: "
        "continue that run with the code that made it, or start a new one")


def _flip_a_weight(path) -> bytes:
    """The file with one byte of its largest tensor record inverted."""
    with zipfile.ZipFile(path) as archive:
        record = max(archive.infolist(), key=lambda info: info.file_size)
    data = bytearray(path.read_bytes())
    name_length, extra_length = struct.unpack("<HH", data[record.header_offset + 26:][:4])
    data[record.header_offset + 30 + name_length + extra_length + record.file_size // 2] ^= 0xFF
    return bytes(data)


@pytest.mark.parametrize(("damage", "reason"), [
    (lambda path: path.read_bytes()[: path.stat().st_size // 2], "truncated or corrupt"),
    (lambda path: b"", "empty file"),
    (_flip_a_weight, "corrupt checkpoint (record checkpoint/data/"),
])
def test_a_damaged_checkpoint_gives_one_line_naming_the_file(tmp_path, damage, reason):
    trainer = Trainer(TrainConfig(env="InvertedPendulum-v5", algo="sac", steps=20,
                                  out=str(tmp_path), eval_episodes=1),
                      tiny_config("InvertedPendulum-v5", "sac", epoch_length=20), quiet=True)
    trainer.run()
    path = tmp_path / "checkpoint.pt"
    path.write_bytes(damage(path))
    with pytest.raises(checkpoint.CheckpointError) as failed:
        Trainer.resume(tmp_path)
    message = str(failed.value)
    assert message.startswith(f"{path}: {reason}") and "\n" not in message


def test_the_checkpoint_holds_only_tensors_and_plain_python_values(tmp_path):
    trainer = Trainer(TrainConfig(env=ENV, algo="mopac", steps=100, out=str(tmp_path),
                                  eval_episodes=1), tiny_config(ENV, "mopac"), quiet=True)
    trainer.run()
    plain = (torch.Tensor, dict, list, tuple, str, int, float, bool, type(None))

    def check(value, where):
        assert isinstance(value, plain), f"{where}: {type(value)}"
        items = value.items() if isinstance(value, dict) else (
            enumerate(value) if isinstance(value, list | tuple) else ())
        for key, item in items:
            check(item, f"{where}.{key}")

    bundle = torch.load(tmp_path / "checkpoint.pt", weights_only=True)
    check(bundle, "bundle")
    assert isinstance(bundle["state"]["agent"]["env_buffer"]["obs"], torch.Tensor)
    assert isinstance(bundle["state"]["envs"]["env"]["mujoco"], torch.Tensor)
