"""The study on Ray (`--backend ray`): a tiny sweep on a real local Ray writes every run folder,
a rerun with a larger budget resumes the partial runs, one with the same budget skips them, the
summary comes from the folders, and a failed run is reported with its folder."""

import csv
import logging
import os
import sys
from pathlib import Path

import pytest

# Ray's one-machine mode (its default on macOS and Windows), read when ray is imported: the test
# cluster listens and talks on 127.0.0.1 only, not on the machine's network address.
os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] = "0"
import ray

from mopac_core import checkpoint
from mopac_study import study
from tests.mopac_study.test_study import TINY

ENV = "InvertedPendulum-v5"


@pytest.fixture(scope="module")
def local_ray(tmp_path_factory):
    """One local Ray of two CPUs on 127.0.0.1 for the module, its files in pytest's temp dir
    (no token auth, so nothing written to ~/.ray); none of its processes left afterwards."""
    with pytest.MonkeyPatch.context() as env:
        env.setenv("RAY_AUTH_MODE", "disabled")
        before = _descendants(os.getpid())  # e.g. multiprocessing's resource tracker: not Ray's
        ray.init(address="local", num_cpus=2, include_dashboard=False,
                 logging_level=logging.WARNING, _temp_dir=str(tmp_path_factory.mktemp("ray")))
        try:
            assert ray.util.get_node_ip_address() == "127.0.0.1"
            yield
        finally:
            started = _descendants(os.getpid()) - before  # the raylet, its workers, ...
            ray.shutdown()
    assert started and not [pid for pid in started if _alive(pid)]


def _descendants(pid: int) -> set[int]:
    """The processes below `pid`."""
    children: dict[int, list[int]] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            ppid = int(stat.read_text().rsplit(")", 1)[1].split()[1])
        except OSError:  # exited meanwhile
            continue
        children.setdefault(ppid, []).append(int(stat.parent.name))
    found, todo = set(), [pid]
    while todo:
        below = children.get(todo.pop(), [])
        found.update(below)
        todo += below
    return found


def _alive(pid: int) -> bool:
    """Whether process `pid` still runs (a zombie has exited)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def _tasks(out: Path, steps: int, *extra: str) -> list[str]:
    return ["tasks", "--tasks", ENV, "--algos", "sac,mopac", "--seeds", "2", "--steps",
            str(steps), "--out", str(out), "--threshold", f"{ENV}=5", *TINY, *extra]


def _rows(run: Path) -> list[dict[str, str]]:
    with (run / "progress.csv").open() as f:
        return list(csv.DictReader(f))


def _checkpoint_steps(run: Path) -> int:
    return int(checkpoint.load(run)["state"]["agent"]["counts"]["env_steps"])


def test_sweep_on_ray_resumes_skips_and_summarises(local_ray, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)  # a relative --out: the workers get it made absolute
    out = tmp_path / "study"
    runs = [out / ENV / algo / f"seed{seed}" for seed in (0, 1) for algo in ("sac", "mopac")]
    ray_args = ("--backend", "ray", "--jobs", "2")

    assert study.main(_tasks(Path("study"), 150, *ray_args)) == 0
    for run in runs:
        assert _checkpoint_steps(run) == 150
        assert [int(r["env_steps"]) for r in _rows(run)] == [50, 100, 150]
    first_rows = {run: _rows(run) for run in runs}
    printed = capsys.readouterr().out
    assert all(f"{run}: trained, now 150 steps" in printed for run in runs)

    assert study.main(_tasks(out, 300, *ray_args)) == 0
    printed = capsys.readouterr().out
    for run in runs:  # resumed, not restarted: the first epochs' rows are kept as they were
        assert f"{run}: resumed at 150 steps, now 300 steps" in printed
        assert _checkpoint_steps(run) == 300
        rows = _rows(run)
        assert [int(r["env_steps"]) for r in rows] == [50, 100, 150, 200, 250, 300]
        assert rows[:3] == first_rows[run]

    mtimes = [(run / "checkpoint.pt").stat().st_mtime_ns for run in runs]
    assert study.main(_tasks(out, 300, *ray_args)) == 0
    printed = capsys.readouterr().out
    assert all(f"{run}: done (300 steps), skipped" in printed for run in runs)
    assert [(run / "checkpoint.pt").stat().st_mtime_ns for run in runs] == mtimes

    for name in ("summary.csv", "summary.md"):
        (out / name).unlink()
    assert study.main(_tasks(out, 300, "--summary-only")) == 0
    with (out / "summary.csv").open() as f:
        summary = {r["algo"]: r for r in csv.DictReader(f)}
    assert set(summary) == {"sac", "mopac"}
    for algo, row in summary.items():
        assert row["seeds"] == "2" and row["env_steps"] == "300"
        finals = [float(_rows(out / ENV / algo / f"seed{s}")[-1]["eval/return"]) for s in (0, 1)]
        assert row["final_per_seed"] == " ".join(f"{x:.3f}" for x in finals)
    table = (out / "summary.md").read_text()
    assert f"| {ENV} | sac | 2 | 300 |" in table and f"| {ENV} | mopac | 2 | 300 |" in table


def test_a_failed_run_names_its_folder_after_the_others_finished(local_ray, tmp_path):
    out = tmp_path / "study"
    args = ["tasks", "--tasks", f"NoSuchEnv-v0,{ENV}", "--algos", "sac", "--seeds", "1",
            "--steps", "50", "--out", str(out), *TINY, "--backend", "ray", "--jobs", "2"]
    with pytest.raises(RuntimeError, match="1 of 2 runs failed") as failure:
        study.main(args)
    assert f"{out / 'NoSuchEnv-v0' / 'sac' / 'seed0'}: NameNotFound" in str(failure.value)
    assert _checkpoint_steps(out / ENV / "sac" / "seed0") == 50


def test_address_needs_the_ray_backend(tmp_path, capsys):
    with pytest.raises(SystemExit) as refused:
        study.main(_tasks(tmp_path, 150, "--address", "auto"))
    assert refused.value.code == 2
    assert "--address is a Ray cluster's address: it needs --backend ray" in \
        capsys.readouterr().err
    assert not tmp_path.joinpath(ENV).exists()


def test_the_ray_backend_without_ray_says_how_to_install_it(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` fails as if not installed
    monkeypatch.delitem(sys.modules, "mopac_study.ray_backend", raising=False)
    with pytest.raises(SystemExit, match=r"pip install '\.\[cluster\]'"):
        study.main(_tasks(tmp_path, 150, "--backend", "ray"))
    assert not tmp_path.joinpath(ENV).exists()
