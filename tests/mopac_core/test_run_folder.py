"""One process trains in a run folder at a time: another is refused before it writes anything,
in one line from the command line, and the lock goes with its holder's process however that
process ends (real processes holding a real flock)."""

import csv
import subprocess
import sys
from pathlib import Path

import pytest

from mopac_core.run_folder import RunFolderBusy, lock, release
from mopac_core.trainer import TrainConfig, Trainer
from tests.mopac_core.tiny import tiny_config

ENV = "InvertedPendulum-v5"
HOLD = ("import sys, time; from mopac_core.run_folder import lock; lock(sys.argv[1]); "
        "print('held', flush=True); time.sleep(600)")


def holder(folder: Path) -> subprocess.Popen:
    """Another process holding `folder`'s lock (returned once it holds it)."""
    proc = subprocess.Popen([sys.executable, "-c", HOLD, str(folder)], stdout=subprocess.PIPE,
                            text=True)
    assert proc.stdout.readline().strip() == "held"
    return proc


def stop(proc: subprocess.Popen) -> None:
    proc.kill()  # SIGKILL: no clean-up of its own, the kernel drops the lock
    proc.wait(timeout=60)
    proc.stdout.close()


def trainer(out: Path, steps: int = 100) -> Trainer:
    return Trainer(TrainConfig(env=ENV, algo="sac", steps=steps, out=str(out), eval_episodes=1),
                   tiny_config(ENV, "sac"), quiet=True)


def rows(run: Path) -> list[dict]:
    with (run / "progress.csv").open() as f:
        return list(csv.DictReader(f))


def test_a_second_process_is_refused_before_it_writes_and_a_killed_holder_frees_the_folder(
        tmp_path):
    other = holder(tmp_path)
    try:
        run = trainer(tmp_path)
        with pytest.raises(RunFolderBusy, match=f"another process \\(pid {other.pid}\\)"):
            run.run()
        assert sorted(p.name for p in tmp_path.iterdir()) == [".lock"]  # nothing written
    finally:
        stop(other)
    run.run()
    assert len(rows(tmp_path)) == 1 and (tmp_path / "checkpoint.pt").exists()


def test_the_command_line_refuses_to_resume_a_run_another_process_trains_in_one_line(tmp_path):
    trainer(tmp_path).run()
    before = (tmp_path / "checkpoint.pt").read_bytes()
    other = holder(tmp_path)
    try:
        result = subprocess.run([sys.executable, "-m", "mopac_core", "train", "--resume",
                                 str(tmp_path), "--steps", "200"], capture_output=True,
                                text=True, timeout=600)
    finally:
        stop(other)
    assert result.returncode == 2, result.stderr
    assert result.stderr.splitlines() == [
        f"error: {tmp_path.resolve()}: another process (pid {other.pid}) is training in this run "
        "folder; wait for it to end, stop it, or choose another folder"]
    assert len(rows(tmp_path)) == 1 and (tmp_path / "checkpoint.pt").read_bytes() == before
    resumed = Trainer.resume(tmp_path, steps=200, quiet=True)  # its holder gone: it continues
    resumed.run()
    assert [int(r["env_steps"]) for r in rows(tmp_path)] == [100, 200]


def test_a_process_takes_its_own_lock_again_and_another_may_once_it_is_released(tmp_path):
    lock(tmp_path)
    lock(tmp_path)  # this process holds it: at once
    other = subprocess.run([sys.executable, "-c", HOLD.replace("time.sleep(600)", "0"),
                            str(tmp_path)], capture_output=True, text=True, timeout=300)
    assert other.returncode == 1 and other.stdout == "", other.stdout
    assert other.stderr.splitlines()[-1].startswith("mopac_core.run_folder.RunFolderBusy: ")
    release(tmp_path)
    stop(holder(tmp_path))


def test_a_resume_whose_checkpoint_another_process_saved_again_since_is_refused(tmp_path):
    trainer(tmp_path).run()
    stale = Trainer.resume(tmp_path, steps=300, quiet=True)  # read at 100 steps
    subprocess.run([sys.executable, "-m", "mopac_core", "train", "--resume", str(tmp_path),
                    "--steps", "200"], capture_output=True, text=True, timeout=600, check=True)
    with pytest.raises(RunFolderBusy, match="its checkpoint changed after it was read"):
        stale.run()
    assert [int(r["env_steps"]) for r in rows(tmp_path)] == [100, 200]  # the other's run kept
    Trainer.resume(tmp_path, steps=300, quiet=True).run()
    assert [int(r["env_steps"]) for r in rows(tmp_path)] == [100, 200, 300]
