"""A study's runs as Ray tasks, on a new local Ray or on a cluster (`--backend ray`).

Each run is one task of one CPU that calls `study.execute`, so a finished run is skipped and a
partial one resumed exactly as with the local backend. The workers write the run folders
themselves: on a cluster, OUT must be on a filesystem every node mounts at the same path.
Imported only for `--backend ray`; the rest of the study runner needs no Ray.
"""

from __future__ import annotations

import dataclasses
import logging
import os
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

from mopac_study.study import BackendUnavailable, RunSpec, execute

try:
    import ray
except ImportError as err:
    raise BackendUnavailable("--backend ray needs Ray, which is not installed: "
                             "pip install '.[cluster]'") from err


@ray.remote(num_cpus=1)
def _execute(spec: RunSpec) -> str:
    """One run on a Ray worker: `execute`, quietly; returns its result line."""
    return execute(spec, quiet=True)


def worker_env() -> dict[str, str]:
    """The runs' environment variables: one torch thread each, and this process's MUJOCO_GL."""
    env = {"OMP_NUM_THREADS": "1"}
    if "MUJOCO_GL" in os.environ:
        env["MUJOCO_GL"] = os.environ["MUJOCO_GL"]
    return env


@contextmanager
def connected(address: str | None, cpus: int) -> Iterator[None]:
    """Inside, this process is connected to Ray: the Ray it already was connected to, else the
    cluster at `address`, else a new local Ray of `cpus` CPUs. On leaving, disconnects (and
    stops the local Ray) only if it connected itself."""
    if ray.is_initialized():
        yield
        return
    local = address is None
    ray.init(address="local" if local else address, num_cpus=cpus if local else None,
             include_dashboard=False, logging_level=logging.WARNING)
    try:
        yield
    finally:
        ray.shutdown()


def run_on_ray(specs: Sequence[RunSpec], jobs: int = 1, address: str | None = None
               ) -> list[str]:
    """Execute every run as a Ray task (on the Ray of `connected(address, jobs)`), print each
    run's line as it finishes and return the lines in the order of `specs`. Run folders are
    made absolute first, so a worker with another working directory writes the same place.
    Raises RuntimeError naming the folder of every failed run once all the others finished."""
    specs = [dataclasses.replace(s, folder=str(Path(s.folder).resolve())) for s in specs]
    lines = [""] * len(specs)
    failed: list[tuple[str, Exception]] = []
    with connected(address, jobs):
        task = _execute.options(runtime_env={"env_vars": worker_env()})
        index = {task.remote(spec): i for i, spec in enumerate(specs)}
        pending = list(index)
        while pending:
            [ref], pending = ray.wait(pending)
            try:
                lines[index[ref]] = ray.get(ref)
            except ray.exceptions.RayError as err:
                failed.append((specs[index[ref]].folder, err))
                continue
            print(lines[index[ref]], flush=True)
    if failed:
        reasons = [f"{folder}: {_reason(err)}" for folder, err in failed]
        raise RuntimeError(f"{len(failed)} of {len(specs)} runs failed:\n" + "\n".join(reasons)
                           ) from failed[0][1]
    return lines


def _reason(err: Exception) -> str:
    """The error a run raised on its worker (or Ray's, when the worker itself failed)."""
    cause = getattr(err, "cause", None) or err
    return f"{type(cause).__name__}: {cause}"
