"""Sample-efficiency study: every algorithm on the same tasks, seeds and env-step budget.

    python -m mopac_study tasks --tasks valve,knob --algos mopac,mbpo,sac --seeds 3 \
        --steps 2500 --out runs/study [--set key=value ...] [--jobs 1]
    python -m mopac_study random --tasks gaiting --episodes 20
    python -m mopac_study critic OUT/valve/mbpo/seed0 OUT/valve/sac/seed0

Arms beside the plain algorithms change one setting of one algorithm, for ablations with
everything else equal: `--arm mpr_off=mopac,mpr.enabled=False --arm mbpo_r08=mbpo,real_ratio=0.8`.

One run folder per (task, arm, seed) at OUT/TASK/ARM/seedS, trained by the ordinary Trainer:
a finished run is skipped, a partial one continues from its checkpoint (Trainer.resume), so an
interrupted study is continued by running the same command again. An archived finished run
copied back into OUT counts as finished too. After the runs, OUT holds
summary.csv, summary.md and one learning-curve PNG per task (TASK.png). `critic` prints what
the critics of finished or partial runs learned from (mopac_study/critic.py).
`--archive DEST` then copies each run's logs and final evaluation, without the checkpoints, to
DEST: the study's evidence, small enough to commit, summarised again by `--out DEST
--summary-only`.

`--backend ray` runs every run as a Ray task instead: on a new local Ray of --jobs CPUs, or with
`--address auto` (or HOST:PORT, ray://HOST:10001) on a cluster, OUT then being on a filesystem
every node sees (`pip install .[cluster]`; mopac_study/ray_backend.py).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import shutil
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np

from mopac_core.config import ALGOS, AgentConfig, apply_override, from_dict, preset, to_dict
from mopac_core.plot import load_curve, save_figure


@dataclass(frozen=True)
class Task:
    env: str
    """Gymnasium id"""
    threshold: float | None
    """eval return (mean of the eval episodes of one epoch) that counts as solved"""
    why: str = ""
    """how the threshold was chosen"""


# Thresholds fixed before any learning result was looked at, from scripted and random episodes
# of the simulated hand (returns are rad of object rotation per 50-step episode).
TASKS: dict[str, Task] = {
    "valve": Task("OpenHandValve-v0", 4.0,
                  "scripted twist gait 10.9-13.8 rad over 5 seeds; random actions: max 1.63 rad "
                  "over 40 episodes (`random`): 4.0 is over twice the best random episode and "
                  "below every scripted one"),
    "knob": Task("OpenHandKnob-v0", 1.5,
                 "scripted twist gait 2.92 rad; random actions: max |return| 0.42 rad over 40 "
                 "episodes (`random`): 1.5 is over three times the best random episode and about "
                 "half of the scripted gait"),
    "gaiting": Task("OpenHandGaiting-v0", 2.0,
                    "scripted finger gait 3.6-6.1 rad over 12 seeded starts (5.8 from the one "
                    "start of the scene before 2026-12-24); random actions: mean 0.06, std 0.45, "
                    "max 1.04 rad over 100 episodes (`random --seed 1000`; 0.05, 0.47, 1.18 "
                    "before): 2.0 rad is above every random episode and ~4 std of one"),
}
"""Measured on the scenes with the valve and knob at 0.405 m (2026-12-18, after the finger-trap
fix); the thresholds are those fixed before: on the scenes 15 mm lower, valve scripted 5.2-11.5,
random max 1.98; knob 2.66 / 0.37 (with the servos' back-EMF), and on the faster sim before it
valve 7.1-7.7 / 2.57, knob 3.1 / 0.49, gaiting random max 1.38."""

_T95 = (12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228,
        2.201, 2.179, 2.160, 2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086)
"""two-sided 95 % Student-t quantiles for 1..20 degrees of freedom"""

SUMMARY_COLUMNS = ("task", "algo", "seeds", "seed_ids", "partial", "env_steps", "threshold",
                   "reached", "steps_to_threshold", "steps_to_threshold_per_seed",
                   "final_return", "final_ci95_low", "final_ci95_high", "final_per_seed",
                   "final30_return", "final30_ci95_low", "final30_ci95_high", "final30_per_seed",
                   "window", "window_return", "window_ci95_low", "window_ci95_high",
                   "window_per_seed", "wall_s_per_run", "wall_s_total")
FINAL_EPISODES, FINAL_SEED = 30, 123_456
"""the final policy of every finished run is evaluated again on this many fresh deterministic
episodes from this seed (`final_evaluation`)"""


def task_spec(name: str, thresholds: dict[str, float] | None = None) -> Task:
    """The Task of a short name (valve, knob, gaiting) or of any Gymnasium id (no threshold
    unless `thresholds` gives one)."""
    thresholds = thresholds or {}
    if name in TASKS:
        task = TASKS[name]
        return Task(task.env, thresholds.get(name, task.threshold), task.why)
    if "-v" not in name:
        raise ValueError(f"unknown task {name!r}: use {', '.join(TASKS)} or a Gymnasium id")
    return Task(name, thresholds.get(name), "given on the command line" if name in thresholds
                else "")


def diff_ci95(a: Sequence[float], b: Sequence[float]) -> tuple[float, float]:
    """(mean(a) - mean(b), half width of its 95 % Welch interval); nan width below 2 each."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    diff = float(a.mean() - b.mean())
    if len(a) < 2 or len(b) < 2:
        return diff, math.nan
    va, vb = a.var(ddof=1) / len(a), b.var(ddof=1) / len(b)
    if va + vb == 0:
        return diff, 0.0
    dof = (va + vb) ** 2 / (va ** 2 / (len(a) - 1) + vb ** 2 / (len(b) - 1))
    t = _T95[min(max(round(dof), 1), len(_T95)) - 1] if dof <= len(_T95) else 1.96
    return diff, float(t * math.sqrt(va + vb))


def ci95(values: Sequence[float]) -> tuple[float, float]:
    """(mean, half width of the 95 % Student-t interval of the mean); half width nan for n < 2."""
    x = np.asarray(values, float)
    if len(x) < 2:
        return (float(x.mean()) if len(x) else math.nan), math.nan
    t = _T95[len(x) - 2] if len(x) - 1 <= len(_T95) else 1.96
    return float(x.mean()), float(t * x.std(ddof=1) / math.sqrt(len(x)))


# -- running -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class Arm:
    """One line of a study: an algorithm and the settings that differ from its preset."""

    name: str
    algo: str
    overrides: tuple[str, ...] = ()


def parse_arm(text: str) -> Arm:
    """`NAME=ALGO[,key=value...]` (e.g. `mpr_off=mopac,mpr.enabled=False`) -> Arm."""
    name, _, rest = text.partition("=")
    algo, *overrides = rest.split(",")
    if not name or algo not in ALGOS or any("=" not in o for o in overrides):
        raise ValueError(f"--arm {text!r}: expected NAME=ALGO[,key=value...] with ALGO one of "
                         f"{', '.join(ALGOS)}")
    return Arm(name, algo, tuple(overrides))


@dataclass(frozen=True)
class RunSpec:
    task: str
    env: str
    algo: str
    seed: int
    steps: int
    folder: str
    overrides: tuple[str, ...] = ()
    eval_episodes: int = 5
    arm: str = ""
    """the arm's name (the algo's when empty)"""
    arm_overrides: tuple[str, ...] = ()
    """the arm's own settings, applied after the study's"""
    snapshot_every: int = 0
    """keep the checkpoint every this many env steps (TrainConfig.snapshot_every); how the run
    is kept, not what it trains: a resume may change it"""

    @property
    def line(self) -> str:
        """What the run is a seed of in summaries and plots: its arm."""
        return self.arm or self.algo


def agent_config(spec: RunSpec) -> AgentConfig:
    """The preset of (env, algo) with the study's overrides: first the `key=value` ones (every
    algorithm), then the `ALGO:key=value` ones of this algorithm, then the arm's. A setting that
    does not exist is an error (KeyError)."""
    cfg = preset(spec.env, spec.algo)
    mine = []
    for assignment in spec.overrides:
        if ":" not in assignment.partition("=")[0]:
            apply_override(cfg, assignment)
            continue
        algo, _, assignment = assignment.partition(":")
        if algo not in ALGOS:
            raise ValueError(f"--set {algo}:...: unknown algo {algo!r}")
        if algo == spec.algo:
            mine.append(assignment)
    for assignment in (*mine, *spec.arm_overrides):
        apply_override(cfg, assignment)
    return cfg


def plan(tasks: Sequence[str], algos: Sequence[str], seeds: Sequence[int],
         steps: int | dict[str, int], out: str | Path, overrides: Sequence[str] = (),
         eval_episodes: int = 5, thresholds: dict[str, float] | None = None,
         arms: Sequence[Arm] = (), snapshot_every: int = 0) -> list[RunSpec]:
    """The study's runs, ordered task by task, then seed by seed, then algorithm (the plain
    algorithms, then the arms): a study cut off early has the same seeds for every line of its
    first tasks. `steps`: env steps per run, one budget for all tasks or one per task."""
    budgets = steps if isinstance(steps, dict) else dict.fromkeys(tasks, steps)
    if missing := [task for task in tasks if task not in budgets]:
        raise ValueError(f"no --steps budget for {', '.join(missing)}")
    for algo in algos:
        if algo not in ALGOS:
            raise ValueError(f"unknown algo {algo!r}; choose from {', '.join(ALGOS)}")
    lines = [Arm(algo, algo) for algo in algos] + list(arms)
    names = [arm.name for arm in lines]
    if len(set(names)) < len(names):
        raise ValueError(f"two lines of the study share a name: {names}")
    return [RunSpec(task, task_spec(task, thresholds).env, arm.algo, seed, budgets[task],
                    str(Path(out) / task / arm.name / f"seed{seed}"), tuple(overrides),
                    eval_episodes, "" if arm.name == arm.algo else arm.name, arm.overrides,
                    snapshot_every)
            for task in tasks for seed in seeds for arm in lines]


def run_status(spec: RunSpec) -> tuple[str, int]:
    """('new' | 'partial' | 'done', env steps the run has). A folder without a checkpoint is
    'done' when it holds a finished run's RECORD (an `archive`d copy put back, its final
    evaluation cached), so a study moved to a new machine trains only what is missing.
    Raises ValueError when the folder holds a run with other settings than `spec` (a study never
    mixes settings), or a partial record without its checkpoint (it cannot be continued)."""
    from mopac_core import checkpoint

    folder = Path(spec.folder)
    if (folder / checkpoint.FILENAME).exists():
        bundle = checkpoint.load(folder)
        _check_settings(spec, bundle["config"])
        steps = int(bundle["state"]["agent"]["counts"]["env_steps"])
        return ("done" if steps >= spec.steps else "partial"), steps
    steps = _logged_steps(spec)
    if steps == 0:  # nothing, or a run stopped before its first epoch: nothing is lost
        return "new", 0
    _check_settings(spec, json.loads((folder / "config.json").read_text()))
    if steps >= spec.steps and final_evaluation(spec) is not None:
        return "done", steps
    raise ValueError(f"{folder} holds the log of a run at {steps} of {spec.steps} steps without "
                     "its checkpoint (or, finished, without its eval_final.json): it cannot be "
                     "continued; delete the folder to train the run again")


def _check_settings(spec: RunSpec, config: dict) -> None:
    """Refuse a run folder whose stored config (config.json's, or a checkpoint's) is not spec's."""
    train = config["train"]
    mine = (spec.env, spec.algo, spec.seed, spec.eval_episodes)
    theirs = (train["env"], train["algo"], train["seed"], train["eval_episodes"])
    # through from_dict: a setting added since the run was made compares at its default, which
    # is what the code did before the setting existed
    stored = to_dict(from_dict(config["agent"]))
    if mine != theirs or _normal(stored) != _normal(to_dict(agent_config(spec))):
        raise ValueError(f"{spec.folder} holds a run with other settings than this study; "
                         "use another --out or delete the folder")


def _normal(cfg: dict) -> str:
    return json.dumps(cfg, sort_keys=True)  # tuples and lists compare equal once in JSON


def execute(spec: RunSpec, quiet: bool = False) -> str:
    """Train one run to spec.steps (skip, resume or start); return what was done."""
    from mopac_core.trainer import TrainConfig, Trainer

    status, steps = run_status(spec)
    if status == "done":
        return f"{spec.folder}: done ({steps} steps), skipped"
    if status == "partial":
        trainer = Trainer.resume(spec.folder, spec.steps, quiet=quiet,
                                 settings={"snapshot_every": spec.snapshot_every})
        what = f"resumed at {steps} steps"
    else:
        cfg = TrainConfig(env=spec.env, algo=spec.algo, steps=spec.steps, seed=spec.seed,
                          out=spec.folder, eval_episodes=spec.eval_episodes,
                          snapshot_every=spec.snapshot_every)
        trainer = Trainer(cfg, agent_config(spec), quiet=quiet)
        what = "trained"
    if not quiet:
        print(f"{spec.folder}: {spec.algo} on {spec.env}, seed {spec.seed}, {what}", flush=True)
    trainer.run()
    return f"{spec.folder}: {what}, now {trainer.agent.env_steps} steps"


BACKENDS = ("local", "ray")


class BackendUnavailable(ImportError):
    """A backend's packages are not installed (the message says which extra brings them)."""


def run_study(specs: Sequence[RunSpec], jobs: int = 1, backend: str = "local",
              address: str | None = None) -> list[str]:
    """Execute every run: `local`, `jobs` processes at a time (1 = in this process, in order);
    `ray`, as Ray tasks on the cluster at `address` or on a new local Ray of `jobs` CPUs
    (`ray_backend.run_on_ray`)."""
    if backend not in BACKENDS or (address is not None and backend != "ray"):
        raise ValueError(f"backend {backend!r}, address {address!r}: the backends are "
                         f"{', '.join(BACKENDS)}, and an address is a Ray cluster's")
    for spec in specs:
        run_status(spec)  # refuse a mismatched folder before spending time on the others
    if backend == "ray":
        from mopac_study.ray_backend import run_on_ray

        return run_on_ray(specs, jobs, address)
    if jobs <= 1:
        return [print(line, flush=True) or line for line in map(execute, specs)]
    with ProcessPoolExecutor(jobs, mp_context=get_context("spawn")) as pool:
        lines = list(pool.map(execute, specs, [True] * len(specs)))
    for line in lines:
        print(line, flush=True)
    return lines


def final_evaluation(spec: RunSpec, episodes: int = FINAL_EPISODES,
                     seed: int = FINAL_SEED) -> np.ndarray | None:
    """Returns [episodes] of deterministic episodes of the run's final policy, each from a fresh
    start (`reset(seed=seed + i)`: the scene restarted, the hand open at rest, on the valve a
    random start angle), so a policy that turns the valve only from some angles
    is measured over many, not stuck at one. Cached in the run folder's eval_final.json for the
    log's last epoch, which is read without the checkpoint (an `archive`d run); None when there
    is neither. The run folder is otherwise only read."""
    from mopac_core import checkpoint
    from mopac_core.trainer import Trainer

    folder = Path(spec.folder)
    cache = folder / "eval_final.json"
    # the checkpoint is saved with every logged epoch: its step count is the log's last one
    key = {"env_steps": _logged_steps(spec), "episodes": episodes, "seed": seed,
           "starts": "seeded restart per episode"}
    if cache.exists():
        stored = json.loads(cache.read_text())
        if {k: stored.get(k) for k in key} == key:
            return np.array(stored["returns"])
    if not (folder / checkpoint.FILENAME).exists():
        return None
    trainer = Trainer.resume(folder, quiet=True)  # writes nothing before `run`
    key["env_steps"] = trainer.agent.env_steps
    returns = []
    for i in range(episodes):
        trainer.eval_env.reset(seed=seed + i)
        returns += trainer.evaluate(1)
    cache.write_text(json.dumps({**key, "returns": returns}))
    return np.array(returns)


# -- summary -----------------------------------------------------------------------------------
def _logged_steps(spec: RunSpec) -> int:
    """Env steps of the run's last logged epoch (0 if none)."""
    path = Path(spec.folder) / "progress.csv"
    steps = load_curve(path.parent)[0] if path.exists() else []
    return int(steps[-1]) if len(steps) else 0


def results_of(runs: Sequence[RunSpec]) -> list[RunSpec]:
    """The runs a summary uses: the finished ones, or (while none has finished) every run that
    logged an epoch, so runs of different lengths are never averaged together."""
    finished = [s for s in runs if _logged_steps(s) >= s.steps]
    return finished or [s for s in runs if _logged_steps(s) > 0]


def steps_to_threshold(steps: np.ndarray, returns: np.ndarray, threshold: float) -> float:
    """First env-step count whose eval return reaches `threshold` (nan if none)."""
    hit = np.flatnonzero(returns >= threshold)
    return float(steps[hit[0]]) if len(hit) else math.nan


def window_mean(steps: np.ndarray, returns: np.ndarray, window: tuple[int, int]) -> float:
    """Mean eval return of a curve at env steps lo..hi (inclusive); nan until it reached hi. On
    a task whose single evaluations swing (Hopper's by 2x between epochs) this varies less
    between seeds than the last evaluation does."""
    lo, hi = window
    inside = (steps >= lo) & (steps <= hi)
    return float(returns[inside].mean()) if len(steps) and steps[-1] >= hi and inside.any() \
        else math.nan


def _mean_ci(values: Sequence[float], prefix: str) -> dict[str, object]:
    """The `{prefix}_return`, `_ci95_low`, `_ci95_high` and `_per_seed` columns of a row."""
    if not len(values):
        return {f"{prefix}_return": "", f"{prefix}_ci95_low": "", f"{prefix}_ci95_high": "",
                f"{prefix}_per_seed": ""}
    mean, half = ci95(values)
    return {f"{prefix}_return": round(mean, 3),
            f"{prefix}_ci95_low": round(mean - half, 3) if not math.isnan(half) else "",
            f"{prefix}_ci95_high": round(mean + half, 3) if not math.isnan(half) else "",
            f"{prefix}_per_seed": " ".join(f"{v:.3f}" for v in values)}


def summarize(specs: Sequence[RunSpec], thresholds: dict[str, float] | None = None,
              windows: dict[str, tuple[int, int]] | None = None) -> list[dict[str, object]]:
    """One row per (task, line) over its `results_of` runs (`partial` counts the others that
    have logged an epoch); with a window (lo, hi) for the task, also the mean over seeds of
    each run's `window_mean` (runs that have not reached hi left out)."""
    windows = windows or {}
    rows = []
    groups: dict[tuple[str, str], list[RunSpec]] = {}
    for spec in specs:
        groups.setdefault((spec.task, spec.line), []).append(spec)
    for (task, algo), members in groups.items():
        threshold = task_spec(task, thresholds).threshold
        logged = results_of(members)
        if not logged:
            continue
        curves = [load_curve(Path(s.folder)) for s in logged]
        walls = [load_curve(Path(s.folder), "time/wall")[1][-1] for s in logged]
        reach = [steps_to_threshold(x, y, threshold) if threshold is not None else math.nan
                 for x, y in curves]
        reached = [r for r in reach if not math.isnan(r)]
        finished = [s for s in logged if _logged_steps(s) >= s.steps]
        evaluations = [final_evaluation(s) for s in finished]
        lost = [s.folder for s, r in zip(finished, evaluations, strict=True) if r is None]
        if lost:
            raise ValueError(f"finished runs with neither a checkpoint nor an eval_final.json "
                             f"of their last epoch: {', '.join(lost)} (archive a study with "
                             "--archive, which evaluates its finished runs first)")
        final30 = [r.mean() for r in evaluations]
        window = windows.get(task)
        in_window = [] if window is None else [
            m for m in (window_mean(x, y, window) for x, y in curves) if not math.isnan(m)]
        rows.append({
            "task": task, "algo": algo, "seeds": len(curves),
            "seed_ids": " ".join(str(s.seed) for s in logged),
            "partial": sum(_logged_steps(s) > 0 for s in members) - len(logged),
            "env_steps": int(min(x[-1] for x, _ in curves)),
            "threshold": threshold if threshold is not None else "",
            "reached": f"{len(reached)}/{len(curves)}" if threshold is not None else "",
            "steps_to_threshold": round(float(np.mean(reached))) if reached else "",
            "steps_to_threshold_per_seed": " ".join("-" if math.isnan(r) else str(int(r))
                                                    for r in reach),
            **_mean_ci([y[-1] for _, y in curves], "final"), **_mean_ci(final30, "final30"),
            "window": "" if window is None else f"{window[0]}-{window[1]}",
            **_mean_ci(in_window, "window"),
            "wall_s_per_run": round(float(np.mean(walls))), "wall_s_total": round(sum(walls)),
        })
    return rows


def write_summary(rows: Sequence[dict[str, object]], out: str | Path) -> tuple[Path, Path]:
    """summary.csv and summary.md (a Markdown table) in `out`."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    with (out / "summary.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, SUMMARY_COLUMNS)
        writer.writeheader()
        writer.writerows(rows)
    windowed = any(r["window"] for r in rows)
    lines = ["| task | algo | seeds | steps | threshold | reached | steps to threshold "
             "(mean of seeds that reached; per seed) | final eval return (95 % CI) | "
             f"final policy, {FINAL_EPISODES} fresh episodes (95 % CI over seeds) | "
             + ("eval return, mean over a window of steps (95 % CI over seeds) | " if windowed
                else "") + "wall s/run |", "|" + "---|" * (10 + windowed)]

    def cell(r: dict[str, object], prefix: str) -> str:
        ci = (f" [{r[f'{prefix}_ci95_low']}, {r[f'{prefix}_ci95_high']}]"
              if r[f"{prefix}_ci95_low"] != "" else "")
        return f"{r[f'{prefix}_return'] if r[f'{prefix}_return'] != '' else '-'}{ci}"

    for r in rows:
        seeds = f"{r['seeds']}" + (f" (+{r['partial']} unfinished)" if r["partial"] else "")
        window = f"{r['window']}: {cell(r, 'window')} | " if r["window"] else \
            ("- | " if windowed else "")
        lines.append(f"| {r['task']} | {r['algo']} | {seeds} | {r['env_steps']} | "
                     f"{r['threshold']} | {r['reached']} | {r['steps_to_threshold'] or '-'} "
                     f"({r['steps_to_threshold_per_seed']}) | {cell(r, 'final')} | "
                     f"{cell(r, 'final30')} | {window}{r['wall_s_per_run']} |")
    lines += ["", *_target_lines(rows)]
    (out / "summary.md").write_text("\n".join(lines) + "\n")
    return out / "summary.csv", out / "summary.md"


MPR_OFF = "mpr_off"
"""the line name of MoPAC with MPR off (`--arm mpr_off=mopac,mpr.enabled=False`), against which
the summary says per task whether MPR helps"""


def _target_lines(rows: Sequence[dict[str, object]]) -> list[str]:
    """Per task: whether MPR helps (against the `MPR_OFF` line), then MoPAC's steps to
    threshold as a fraction of each other algorithm's and the difference of final returns."""
    lines = []
    for task in dict.fromkeys(r["task"] for r in rows):
        by_algo = {r["algo"]: r for r in rows if r["task"] == task}
        mopac = by_algo.get("mopac")
        if mopac is None:
            continue
        for algo, r in by_algo.items():
            if algo != "mopac" and r["env_steps"] != mopac["env_steps"]:
                lines.append(f"- {task}: MoPAC ({mopac['env_steps']} steps) and {algo} "
                             f"({r['env_steps']} steps) are not compared until both have run "
                             "as far")
        by_algo = {a: r for a, r in by_algo.items() if r["env_steps"] == mopac["env_steps"]}
        if MPR_OFF in by_algo:
            lines.append(_mpr_verdict(task, mopac, by_algo[MPR_OFF]))
        for algo, r in by_algo.items():
            if algo == "mopac":
                continue
            if mopac["steps_to_threshold"] != "" and r["steps_to_threshold"] != "":
                ratio = f"{mopac['steps_to_threshold'] / r['steps_to_threshold']:.2f}x"
            else:
                ratio = "n/a (not reached by every algorithm)"
            which = "final30" if mopac["final30_per_seed"] and r["final30_per_seed"] else "final"
            source = (f"final policies over {FINAL_EPISODES} episodes" if which == "final30"
                      else "last evaluation")
            line = (f"- {task}: MoPAC steps to threshold / {algo}'s = {ratio} "
                    f"(reached {mopac['reached']} vs {r['reached']}); {source}: "
                    + _difference(mopac, r, which))
            if mopac["window_per_seed"] and r["window_per_seed"]:
                line += f"; evaluations over {r['window']} steps: " + \
                    _difference(mopac, r, "window")
            lines.append(line)
    return lines


def _mpr_verdict(task: str, mopac: dict[str, object], off: dict[str, object]) -> str:
    """One sentence: does MPR help on `task`, by how much, with its 95 % Welch interval over
    seeds, on the final policies' returns (their last evaluation while unfinished), and on the
    mean evaluation over the task's window where one was asked for."""
    which = "final30" if mopac["final30_per_seed"] and off["final30_per_seed"] else "final"
    verdict, text = _verdict(mopac, off, which)
    source = (f"final policies over {FINAL_EPISODES} episodes" if which == "final30"
              else "last evaluation")
    sentence = f"- **{task}: MPR {verdict}**: {text} ({source}"
    if not (mopac["window_per_seed"] and off["window_per_seed"]):
        return sentence + ", 95 % Welch interval)"
    verdict, text = _verdict(mopac, off, "window")
    return (sentence + f"); over the evaluations at {off['window']} steps it {verdict}: {text} "
            "(95 % Welch intervals)")


def _verdict(mopac: dict[str, object], off: dict[str, object], prefix: str) -> tuple[str, str]:
    """(verdict: 'helps', 'hurts' or 'has no measurable effect ...'; 'D [low, high], MoPAC A
    against MPR off B, n and m seeds') on the rows' `{prefix}` per-seed values."""
    mine, theirs = (np.array(str(x[f"{prefix}_per_seed"]).split(), float) for x in (mopac, off))
    diff, half = diff_ci95(mine, theirs)
    if math.isnan(half):
        verdict, interval = "cannot be measured (fewer than 2 seeds a line)", ""
    else:
        verdict = ("helps" if diff - half > 0 else "hurts" if diff + half < 0
                   else "has no measurable effect in these seeds")
        interval = f" [{diff - half:+.3f}, {diff + half:+.3f}]"
    return verdict, (f"{diff:+.3f}{interval}, MoPAC {mopac[f'{prefix}_return']} against MPR "
                     f"off {off[f'{prefix}_return']}, {len(mine)} and {len(theirs)} seeds")


def _difference(mopac: dict[str, object], other: dict[str, object], prefix: str) -> str:
    """'A vs B, difference D [low, high] (...)' of two rows' `{prefix}` per-seed values: the
    Welch interval, and the paired one where both rows have the same seeds."""
    mine, theirs = (np.array(str(x[f"{prefix}_per_seed"]).split(), float)
                    for x in (mopac, other))
    diff, half = diff_ci95(mine, theirs)
    interval = f" [{diff - half:.3f}, {diff + half:.3f}]" if not math.isnan(half) else ""
    paired = ""
    seeds = str(mopac["seed_ids"]).split()
    if mopac["seed_ids"] == other["seed_ids"] and len(mine) == len(theirs) == len(seeds) >= 2:
        # the same seeds give both lines the same start states and warm-up data (a window
        # leaves out runs that have not reached its end: then no pairing)
        mean, width = ci95(mine - theirs)
        paired = f"; paired by seed: [{mean - width:.3f}, {mean + width:.3f}]"
    return (f"{mopac[f'{prefix}_return']} vs {other[f'{prefix}_return']}, difference "
            f"{diff:.3f}{interval} (95 % Welch interval over seeds{paired})")


def plot_task(specs: Sequence[RunSpec], task: str, out: str | Path,
              threshold: float | None = None) -> Path | None:
    """Learning curves of one task: eval return vs env steps, mean and 95 % interval over
    seeds (the band where at least two seeds have logged that step), one line per algo or arm,
    over each line's `results_of` runs. MoPAC's arms other than `MPR_OFF` (the second
    ablations) get a panel of their own, beside MoPAC and MPR-off drawn again for reference;
    each line keeps one colour."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    task_specs = [s for s in specs if s.task == task]
    curves = {}
    for name in dict.fromkeys(s.line for s in task_specs):
        runs = results_of([s for s in task_specs if s.line == name])
        if runs:
            curves[name] = [load_curve(Path(s.folder)) for s in runs]
    if not curves:
        return None
    panels = plot_panels(task_specs, list(curves))
    tab20 = plt.get_cmap("tab20").colors
    colours = dict(zip(curves, (tab20[0::2] + tab20[1::2]) * 2))  # the 10 strong ones first
    env = task_specs[0].env
    heading = task if task == env else f"{task} ({env})"
    titles = (heading, f"{heading}: second ablations") if len(panels) > 1 else (heading,)
    fig, axes = plt.subplots(1, len(panels), figsize=(6.5 * len(panels), 4.2), sharey=True,
                             squeeze=False)
    for ax, names, title in zip(axes[0], panels, titles):
        for name in names:
            _draw_curves(ax, curves[name], name, colours[name])
        if threshold is not None:
            ax.axhline(threshold, color="grey", ls="--", lw=1, label=f"threshold {threshold:g}")
        ax.set_title(title)
        ax.set_xlabel("environment steps")
        ax.grid(alpha=0.3)
        ax.legend(fontsize="small")
    axes[0][0].set_ylabel("eval return (mean, 95 % CI over seeds)")
    return save_figure(fig, out)


def plot_panels(specs: Sequence[RunSpec], names: Sequence[str]) -> list[list[str]]:
    """The lines `names` (those with results) of each panel of `plot_task`: first the algos,
    the other algos' arms (e.g. MBPO at another real_ratio) and `MPR_OFF`; then, if there are
    any, MoPAC's other arms (the second ablations), after "mopac" and `MPR_OFF` again."""
    ablations = {s.line for s in specs if s.arm and s.algo == "mopac" and s.line != MPR_OFF}
    panels = [[n for n in names if n not in ablations]]
    if ablations & set(names):
        panels.append([n for n in names if n in ablations or n in ("mopac", MPR_OFF)])
    return [p for p in panels if p]


def _draw_curves(ax, curves: Sequence[tuple[np.ndarray, np.ndarray]], name: str,
                 colour) -> None:
    """One line's mean over its seeds' (env steps, eval return) curves and its 95 % band."""
    xs = np.unique(np.concatenate([x for x, _ in curves]))
    stats = [ci95([y[x == step][0] for x, y in curves if step in x]) for step in xs]
    mean, half = np.array(stats).T
    seeds = f"{len(curves)} seed{'s' * (len(curves) > 1)}"
    ax.plot(xs, mean, marker=".", color=colour, label=f"{name} ({seeds})")
    band = ~np.isnan(half)
    ax.fill_between(xs[band], (mean - half)[band], (mean + half)[band], color=colour, alpha=0.2)


RECORD = ("progress.csv", "config.json", "eval_final.json")
"""what a run folder keeps besides its checkpoint: the log and final evaluation the summary and
plots read, and the settings the run was made with"""


def archive(specs: Sequence[RunSpec], out: str | Path, dest: str | Path) -> list[Path]:
    """Copy every run's RECORD files from OUT to the same place under `dest`, without the
    checkpoints (13-30 MB a run): a study's evidence small enough to keep in the repository,
    and summarised again with `--out DEST --summary-only`. Run after `report` (which writes the
    finished runs' eval_final.json). Returns the files written."""
    written = []
    for spec in specs:
        folder = Path(spec.folder)
        target = Path(dest) / folder.relative_to(out)
        for name in RECORD:
            if (folder / name).exists():
                target.mkdir(parents=True, exist_ok=True)
                written.append(Path(shutil.copy2(folder / name, target / name)))
    return written


def report(specs: Sequence[RunSpec], out: str | Path, thresholds: dict[str, float] | None = None,
           windows: dict[str, tuple[int, int]] | None = None) -> list[Path]:
    """Write summary.csv, summary.md and TASK.png for every task with results; return paths."""
    rows = summarize(specs, thresholds, windows)
    paths = list(write_summary(rows, out))
    for task in dict.fromkeys(s.task for s in specs):
        png = plot_task([s for s in specs if s.task == task], task, Path(out) / f"{task}.png",
                        task_spec(task, thresholds).threshold)
        if png is not None:
            paths.append(png)
    return paths


# -- random baseline ---------------------------------------------------------------------------
def random_returns(env_id: str, episodes: int, seed: int = 0) -> np.ndarray:
    """Returns [episodes] of uniformly random actions in [-1, 1] (what warm-up collects)."""
    from mopac_core.envs import make_env

    env = make_env(env_id)
    env.action_space.seed(seed)
    returns = []
    for i in range(episodes):
        env.reset(seed=seed + i)
        done, total = False, 0.0
        while not done:
            _, reward, terminated, truncated, _ = env.step(env.action_space.sample())
            total += float(reward)
            done = terminated or truncated
        returns.append(total)
    env.close()
    return np.array(returns)


# -- command line ------------------------------------------------------------------------------
def _per_task(items: Sequence[str], cast: Callable[[str], Any], option: str
              ) -> dict[str, Any]:
    """TASK=VALUE items of `option` as {task: cast(VALUE)}; exits naming the option if malformed."""
    try:
        return {k: cast(v) for k, _, v in (item.partition("=") for item in items)}
    except ValueError:
        raise SystemExit(f"{option} expects TASK=VALUE, got {list(items)}") from None


def _window(text: str) -> tuple[int, int]:
    """--window's LO:HI as (lo, hi), lo < hi; ValueError otherwise."""
    lo, hi = (int(x) for x in text.split(":"))
    if not 0 <= lo < hi:
        raise ValueError(f"a window needs 0 <= LO < HI, got {text}")
    return lo, hi


def seeds(text: str) -> range:
    """--seeds: N (seeds 0..N-1) or A:B (seeds A..B-1, as a Python slice), so a study's seeds
    can be split between machines or lanes; argparse.ArgumentTypeError otherwise."""
    lo, _, hi = text.rpartition(":")
    try:
        chosen = range(int(lo), int(hi)) if lo else range(int(hi))
    except ValueError:
        chosen = range(0)
    if not len(chosen) or chosen.start < 0:
        raise argparse.ArgumentTypeError(f"{text!r}: give N > 0 or A:B with 0 <= A < B")
    return chosen


def _budgets(text: str) -> int | dict[str, int]:
    """--steps: N, or TASK=N,TASK=N,..."""
    return int(text) if "=" not in text else _per_task(text.split(","), int, "--steps")


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m mopac_study", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    tasks = sub.add_parser("tasks", help="run (or continue) a study, then summarise and plot")
    tasks.add_argument("--tasks", default="valve,knob,gaiting",
                       help=f"comma list of {', '.join(TASKS)} or Gymnasium ids")
    tasks.add_argument("--algos", default=",".join(ALGOS),
                       help="comma list of plain algorithms (may be empty with --arm)")
    tasks.add_argument("--arm", action="append", default=[], metavar="NAME=ALGO[,KEY=VALUE...]",
                       help="a further line: ALGO with settings changed (an ablation)")
    tasks.add_argument("--seeds", type=seeds, default=range(3),
                       help="N: seeds 0..N-1; A:B: seeds A..B-1 (--seeds 3:5 adds seeds 3-4)")
    tasks.add_argument("--steps", type=_budgets, default=2500, metavar="N|TASK=N,...",
                       help="env steps per run: for every task, or per task "
                            "(valve=5000,gaiting=10000)")
    tasks.add_argument("--out", default="runs/study")
    tasks.add_argument("--eval-episodes", type=int, default=5)
    tasks.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                       help="agent setting of every run (--set updates_per_step=10) or of one "
                            "algorithm's runs (--set mbpo:rollout_start_states=100000)")
    tasks.add_argument("--threshold", action="append", default=[], metavar="TASK=VALUE",
                       help="success threshold of a task (overrides the built-in one)")
    tasks.add_argument("--window", action="append", default=[], metavar="TASK=LO:HI",
                       help="also compare the lines on each run's mean eval return over env "
                            "steps LO..HI of TASK (--window Hopper-v5=10000:20000)")
    tasks.add_argument("--jobs", type=int, default=1,
                       help="training processes at a time (--backend ray without --address: "
                            "the CPUs of the local Ray)")
    tasks.add_argument("--backend", choices=BACKENDS, default="local",
                       help="local: processes on this machine; ray: one Ray task per run")
    tasks.add_argument("--address", metavar="ADDR",
                       help="with --backend ray: the Ray cluster's address (auto, HOST:PORT or "
                            "ray://HOST:10001); OUT must then be on a shared filesystem")
    tasks.add_argument("--snapshot-every", type=int, default=0, metavar="STEPS",
                       help="also keep each run's checkpoint every STEPS env steps as "
                            "checkpoint_STEPS.pt (a multiple of the epoch length)")
    tasks.add_argument("--summary-only", action="store_true",
                       help="do not train; summarise and plot what the runs have logged")
    tasks.add_argument("--archive", metavar="DEST",
                       help="after the summary, copy each run's logs and final evaluation "
                            "(not its checkpoint) to DEST, to keep or to summarise there")
    rand = sub.add_parser("random", help="returns of random actions (for thresholds)")
    rand.add_argument("--tasks", default="valve,knob,gaiting")
    rand.add_argument("--episodes", type=int, default=20)
    rand.add_argument("--seed", type=int, default=0)
    critic_cmd = sub.add_parser("critic", help="a run's critic against the rewards and states "
                                "it learned from (from its checkpoint)")
    critic_cmd.add_argument("runs", nargs="+", metavar="RUN",
                            help="run folders, or checkpoint files (snapshots)")
    critic_cmd.add_argument("--value", action="store_true",
                            help="also the critic against the soft returns its policy earns in "
                            "the real task (a few episodes, each run past its time limit)")
    args = parser.parse_args(argv)
    if args.command == "tasks" and args.address is not None and args.backend != "ray":
        tasks.error("--address is a Ray cluster's address: it needs --backend ray")

    if args.command == "random":
        for name in args.tasks.split(","):
            r = random_returns(task_spec(name).env, args.episodes, args.seed)
            print(f"{name}: {len(r)} random episodes: mean {r.mean():.3f} std {r.std():.3f} "
                  f"min {r.min():.3f} p95 {np.percentile(r, 95):.3f} max {r.max():.3f}")
        return 0

    if args.command == "critic":
        from mopac_core.checkpoint import CheckpointError
        from mopac_core.trainer import load_agent
        from mopac_study import critic

        try:
            rows, values = [], []
            for run in args.runs:  # each checkpoint loaded once
                loaded = load_agent(run)
                rows += critic.diagnose(run, loaded=loaded)
                if args.value:
                    values.append(critic.value_error(run, loaded=loaded))
            print(critic.table(rows))
            if args.value:
                print("\n" + critic.table(values, critic.VALUE_COLUMNS))
        except CheckpointError as err:
            raise SystemExit(f"mopac_study critic: {err}") from None
        return 0

    thresholds = _per_task(args.threshold, float, "--threshold")
    windows = _per_task(args.window, _window, "--window")
    try:
        specs = plan(args.tasks.split(","), [a for a in args.algos.split(",") if a],
                     args.seeds, args.steps, args.out, args.set, args.eval_episodes,
                     thresholds, [parse_arm(a) for a in args.arm], args.snapshot_every)
        for spec in specs:
            agent_config(spec)
        if not args.summary_only:
            run_study(specs, args.jobs, args.backend, args.address)
        for path in report(specs, args.out, thresholds, windows):
            print(path)
        if args.archive:
            print(f"archived {len(archive(specs, args.out, args.archive))} files "
                  f"to {args.archive}")
    except (KeyError, ValueError, BackendUnavailable) as err:
        raise SystemExit(f"mopac_study: error: {err.args[0]}") from None
    return 0
