"""The learner split over two processes: the caller acts, a child process trains.

Training in a thread of the acting process costs acting its latency: the training thread's
Python code holds the GIL between torch kernels, and on two cores the acting callback waits for
it (measured: p50 4 ms -> 14 ms, p99 38 ms -> 83 ms at 20 Hz, `bench/bench_action_latency.py`).
So the `Learner` (model, MPR, SAC, buffers, checkpoints) lives in a child process at a lower CPU
priority; transitions go to it over a pipe and, after every training call, it sends back the
acting policy's weights (`Agent.actor_state`), from which the caller rebuilds its actor.

ROS-free: the learner node wraps it. The child ignores SIGINT (a terminal's Ctrl-C reaches the
whole process group): the caller ends it with `stop()`, which saves. If the caller dies, the
child sees the pipe close, saves and exits.
"""

from __future__ import annotations

import contextlib
import dataclasses
import multiprocessing as mp
import os
import signal
import threading
import time
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from mopac_core.agents import Actor
from mopac_core.run_folder import RunFolderBusy, lock
from mopac_ros.learner.learning import Learner, LearnerConfig

LOCK_WAIT = 60.0
"""s a new training process waits for the run folder's lock: a killed learner's training
process saves its last checkpoint before it exits"""


def act_or_explore(actor: Actor, obs: np.ndarray, warming_up: bool, deterministic: bool,
                   rng: np.random.Generator) -> np.ndarray:
    """The action in [-1, 1]^a for obs [o]: uniform random while `warming_up` (unless
    `deterministic`, an evaluation), else the actor's. ValueError for an observation of the
    wrong size or with a non-finite value, so it never reaches the policy."""
    obs = np.asarray(obs, np.float32)
    if obs.shape != (actor.obs_dim,) or not np.all(np.isfinite(obs)):
        raise ValueError(f"observation must be {actor.obs_dim} finite values, "
                         f"got shape {obs.shape}")
    if warming_up and not deterministic:
        return rng.uniform(-1.0, 1.0, actor.act_dim).astype(np.float32)
    return np.clip(actor(obs, deterministic), -1.0, 1.0)


def _status(learner: Learner) -> dict[str, Any]:
    agent = learner.agent
    return {"epoch": agent.epoch, "env_steps": agent.env_steps, "pending_steps": learner.pending,
            "updates": agent.updates, "evaluations": learner.evaluations,
            "rejected_transitions": learner.rejected, "warming_up": agent.warming_up,
            "done": learner.done, **learner.metrics}


def _open_learner(cfg: LearnerConfig, init_from: str) -> tuple[Learner, str]:
    # the run folder's lock before its checkpoint is read: the training process of a learner
    # that was just killed may still be writing its last one
    lock(cfg.run_dir, wait=LOCK_WAIT)
    if Learner.has_checkpoint(cfg.run_dir):
        learner = Learner.resume(cfg.run_dir, requested=cfg)
        return learner, (f"resumed from {cfg.run_dir}: {learner.agent.env_steps} env steps, "
                         f"{learner.evaluations} evaluations")
    if init_from:
        learner = Learner.resume(init_from, requested=cfg)
        return learner, f"warm-started from {init_from}: {learner.agent.env_steps} env steps"
    return Learner(cfg), f"new {cfg.algo} learner for {cfg.task} in {cfg.run_dir}"


def _plot(learner: Learner) -> None:
    if learner.evaluations:
        from mopac_core.plot import plot_runs

        plot_runs([learner.run_dir], learner.run_dir / "learning_curve.png")


def _serve(conn, cfg_fields: dict[str, Any], init_from: str, niceness: int, plot: bool,
           train_when_idle: float) -> None:
    """The child: observe, train, report, checkpoint, until told to stop or the pipe closes.
    With `train_when_idle` > 0 it trains only once no transition came for that many seconds."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if niceness:
        os.nice(niceness)
    try:
        learner, text = _open_learner(LearnerConfig(**cfg_fields), init_from)
    except (ValueError, RunFolderBusy) as err:  # a bad or mismatched checkpoint, an unknown
        # algo, another process training in the run folder: say why
        conn.send(("error", str(err)))
        return
    agent = learner.agent
    conn.send(("ready", {"log": text, "obs_dim": learner.cfg.obs_dim,
                         "act_dim": learner.cfg.act_dim, "agent_config": learner.agent_cfg,
                         "actor": agent.actor_state(), "status": _status(learner)}))
    evaluations, saves, stopping, told_to_stop = learner.evaluations, 0, False, False
    last_data = time.monotonic()
    while not stopping:
        idle_in = train_when_idle - (time.monotonic() - last_data)
        try:
            if conn.poll(max(0.0, min(idle_in, 0.2)) if learner.pending else 0.2):
                while conn.poll():
                    kind, payload = conn.recv()
                    if kind == "transition":
                        learner.observe(payload)
                        last_data = time.monotonic()
                    elif kind == "save":
                        saves += 1
                    elif kind == "stop":
                        stopping = told_to_stop = True
        except (EOFError, OSError):  # the acting process is gone
            learner.finish()
            return
        idle = time.monotonic() - last_data >= train_when_idle
        if (idle or stopping) and learner.train():
            conn.send(("actor", agent.actor_state()))
        if stopping or learner.done:
            learner.finish()
        elif learner.evaluations > evaluations or saves:
            learner.save()
        else:
            conn.send(("status", _status(learner)))
            continue
        evaluations = learner.evaluations
        if plot:
            _plot(learner)
        conn.send(("saved", {"saves": saves, "status": _status(learner)}))
        saves = 0
        stopping = stopping or learner.done
    # `epochs` done, the checkpoint written: read what the caller still sends until it says stop
    # (or is gone), answering saves. A child that exits with messages unread resets the pipe
    # (ECONNRESET), and the caller loses the last "saved", and with it that the run was done.
    while not told_to_stop:
        try:
            kind, _ = conn.recv()
        except (EOFError, OSError):
            return
        if kind == "save":
            conn.send(("saved", {"saves": 1, "status": _status(learner)}))
        told_to_stop = kind == "stop"


class TrainingProcess:
    """Acting here, training in a child process. `act` and `observe` never wait for training."""

    def __init__(self, cfg: LearnerConfig, init_from: str = "", niceness: int = 10,
                 plot: bool = True, log: Callable[[str], None] = print,
                 start_timeout: float = 600.0, train_when_idle: float = 0.0):
        ctx = mp.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self.process = ctx.Process(target=_serve, name="mopac-trainer", args=(
            child, dataclasses.asdict(cfg), init_from, niceness, plot, train_when_idle))
        self.process.start()
        child.close()
        self.log = log
        if not self._conn.poll(start_timeout):
            self.process.kill()
            raise RuntimeError(f"training process did not start within {start_timeout:.0f} s")
        kind, ready = self._conn.recv()
        if kind == "error":
            self.process.join(60)
            raise ValueError(ready)
        self.log(ready["log"])
        self.obs_dim, self.act_dim = ready["obs_dim"], ready["act_dim"]
        self.agent_cfg = ready["agent_config"]
        self.task, self.run_dir = cfg.task, cfg.run_dir
        self.status: dict[str, Any] = ready["status"]
        # Two actors: new weights go into the idle one, which then becomes the acting one.
        self._actors = [self._make_actor(ready["actor"]), self._make_actor(ready["actor"])]
        self._actor = self._actors[0]
        self._rng = np.random.default_rng(cfg.seed + 1)
        self._send_lock = threading.Lock()
        self._saved = threading.Condition()
        self._save_count = 0
        self.done = threading.Event()
        self.closed = threading.Event()
        self._stopping = threading.Event()
        self.late_transitions = 0
        self._reader = threading.Thread(target=self._read, name="trainer-pipe", daemon=True)
        self._reader.start()

    def _make_actor(self, state: dict[str, Any]) -> Actor:
        from mopac_core.termination import termination_fn

        return Actor(self.agent_cfg, self.obs_dim, self.act_dim, state, termination_fn(self.task))

    def _read(self) -> None:
        while True:
            try:
                kind, payload = self._conn.recv()
            except (EOFError, OSError):
                self.closed.set()
                self.done.set()
                return
            if kind == "actor":
                idle = self._actors[1] if self._actor is self._actors[0] else self._actors[0]
                idle.load(payload)
                self._actor = idle
            elif kind == "status":
                self.status = payload
            elif kind == "saved":
                self.status = payload["status"]
                self.log(f"checkpoint {self.run_dir}/checkpoint.pt")
                with self._saved:
                    self._save_count += 1
                    self._saved.notify_all()
            if self.status.get("done"):
                self.done.set()

    def _send(self, kind: str, payload: Any = None) -> None:
        with self._send_lock:
            self._conn.send((kind, payload))

    def act(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray:
        """Action in [-1, 1]^a for obs [o]: random during warm-up, else the latest policy."""
        return act_or_explore(self._actor, obs, bool(self.status.get("warming_up")),
                              deterministic, self._rng)

    def observe(self, segments: Mapping[str, np.ndarray]) -> None:
        """Queue one transition for the child (it validates, counts rejects in `status`). Once
        the child has stopped (at shutdown, its checkpoint written) a transition still arriving
        is not trained on, nor once it has done its `epochs`: counted in `late_transitions`,
        the first one logged (the recorder's MCAP log still has them, for offline training)."""
        if not (self._stopping.is_set() or self.status.get("done")):
            try:
                self._send("transition", {k: np.asarray(v) for k, v in segments.items()})
                return
            except (BrokenPipeError, OSError):  # the child exited: shutdown
                pass
        self.late_transitions += 1
        if self.late_transitions == 1:
            self.log("transitions arriving after the training process stopped are not trained "
                     "on (the run's MCAP log has them)")

    def save(self, timeout: float = 600.0) -> bool:
        """Checkpoint now (after the training call in progress); True once written."""
        with self._saved:
            target = self._save_count + 1
            self._send("save")
            return self._saved.wait_for(lambda: self._save_count >= target, timeout)

    def stop(self, timeout: float = 300.0) -> None:
        """Let the child log, checkpoint, plot and exit; kill it after `timeout` s."""
        self._stopping.set()
        if self.process.is_alive() and not self.closed.is_set():
            with contextlib.suppress(BrokenPipeError, OSError):
                self._send("stop")
        deadline = time.monotonic() + timeout
        self.process.join(max(0.0, deadline - time.monotonic()))
        if self.process.is_alive():
            self.log(f"training process still running after {timeout:.0f} s: killing it")
            self.process.kill()
            self.process.join(10)

