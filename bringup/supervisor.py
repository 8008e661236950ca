"""Process supervision of a bringup profile: start, watch, log, shut down in order. ROS-free.

Every node is its own process in its own session (so its own process group, and a Ctrl-C in
the terminal reaches only the supervisor). Its stdout and stderr lines are shown as
`[name] line` and appended to RUN_DIR/logs/NAME.log. Nothing is restarted: a critical node
that exits ends the graph (exit code 1), a non-critical one is logged. Shutdown goes stage by
stage in `SHUTDOWN_ORDER` (profiles.py): SIGINT to the stage's processes, then SIGTERM after
their stop timeout (the node's `stop_timeout`, else the profile's `shutdown_timeout`; a stage
waits for its slowest), then SIGKILL after as long again; the next stage starts when the stage
is gone. A second Ctrl-C/SIGTERM hurries the current stage to its next signal.

No node outlives the supervisor: each is started with the Linux parent-death signal
(prctl(PR_SET_PDEATHSIG, SIGTERM), set in the child between fork and exec), so when the
supervisor dies, even by SIGKILL, every node gets the SIGTERM it already handles (actuators torque
off, the learner saves, the recorder closes its MCAP file). The kernel sends it when the *thread*
that forked the child ends, so nodes are only started from the main thread, which lives as long
as the supervisor. A node started by hand has no such parent and is not affected.

Network: every node gets the graph's ROS_DOMAIN_ID, chosen explicitly and printed; a graph does
not start on a domain where an env node, a hand driver or a sim already runs (`domain_check`;
a part of a graph split over hosts checks for the nodes it would duplicate, see exclusive_names).
With LOCALHOST discovery the nodes get the Fast DDS profile config/fastdds_localhost.xml (UDP on
127.0.0.1 and shared memory only), unless the user gives a profiles file of their own.
"""

from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

import yaml

from bringup.profiles import CONFIG_DIR, NodeSpec, Profile, params_document

POLL = 0.05  # s between checks of the processes and of received signals
KILL_WAIT = 5.0  # s to wait for a process after SIGKILL
READY_TIMEOUT = 120.0  # s for a node to make its `ready_file`
ESCALATION = (signal.SIGINT, signal.SIGTERM, signal.SIGKILL)
PR_SET_PDEATHSIG = 1  # linux/prctl.h
PARENT_DEATH_SIGNAL = signal.SIGTERM
_prctl = ctypes.CDLL(None, use_errno=True).prctl if sys.platform == "linux" else None
LOCALHOST_PROFILE = CONFIG_DIR / "fastdds_localhost.xml"
PROFILES_FILE_VARIABLES = ("FASTRTPS_DEFAULT_PROFILES_FILE",  # read by Fast DDS 2 (Jazzy)
                           "FASTDDS_DEFAULT_PROFILES_FILE")  # by Fast DDS 3
HAND_NODES = ("mopac_env", "hand_driver", "sim")
"""ROS node names of which a domain may hold one graph's only: the env commands the hand, the
driver (or the sim standing in for it) obeys whoever publishes /hand/command. Checked by a graph
(or a part of one) that starts a controller or an actuator."""
LEARNER_NODES = ("mopac_learner",)
"""checked by a graph (or part) that starts a learner: two would both answer /mopac/observation"""
DOMAIN_CHECK_WAIT = 5.0  # s for discovery to show the nodes already on the domain


@dataclass
class Process:
    """A started node and what happened to it."""

    spec: NodeSpec
    popen: subprocess.Popen | None = None
    log: IO[str] | None = None
    reader: threading.Thread | None = None
    signals: list[str] = field(default_factory=list)
    """signals the supervisor sent, in order"""
    died_running: bool = False
    """it exited before the supervisor asked it to"""
    start_error: str = ""

    def alive(self) -> bool:
        return self.popen is not None and self.popen.poll() is None

    def describe_exit(self) -> str:
        if self.popen is None:
            return f"not started ({self.start_error})" if self.start_error else "not started"
        code = self.popen.returncode
        if code is None:
            return "still running"
        text = f"exit {code}" if code >= 0 else f"killed by {signal.Signals(-code).name}"
        if self.signals:
            text += f" after {', '.join(self.signals)}"
        elif self.died_running:
            text += " while running"
        else:
            text += " by itself during shutdown"
        return text


class Supervisor:
    """Runs one resolved profile (see profiles.load_profile); `run()` returns the exit code."""

    def __init__(self, profile: Profile, out: IO[str] = sys.stdout,
                 python: str = sys.executable):
        self.profile = profile
        self.out = out
        self.python = python
        self.run_dir = Path(profile.run_dir)
        self.procs = [Process(spec) for spec in profile.nodes]
        self._lock = threading.Lock()
        self._log: IO[str] | None = None
        self._signals: list[int] = []
        self._failed = False

    # ---- set-up ---------------------------------------------------------------------------
    def prepare(self) -> None:
        """Create RUN_DIR/{logs,params}, write the params files and the resolved profile."""
        (self.run_dir / "logs").mkdir(parents=True, exist_ok=True)
        (self.run_dir / "params").mkdir(exist_ok=True)
        self._log = (self.run_dir / "logs" / "bringup.log").open("a", encoding="utf-8")
        for spec in self.profile.nodes:
            if spec.ros:
                self.params_file(spec).write_text(params_document(self.profile, spec))
        snapshot = {"profile": self.profile.name, "ros_domain_id": self.profile.ros_domain_id,
                    "discovery_range": self.profile.discovery_range,
                    "use_sim_time": self.profile.use_sim_time, "run_dir": self.profile.run_dir,
                    "shutdown_timeout": self.profile.shutdown_timeout,
                    "exit_when": None if self.profile.exit_when is None
                    else {"node": self.profile.exit_when.node, "exits": True},
                    "env": self.profile.env, "elsewhere": list(self.profile.elsewhere),
                    "nodes": [{k: v for k, v in vars(s).items() if v is not None}
                              for s in self.profile.nodes]}
        (self.run_dir / "params" / "profile.yaml").write_text(
            "# the profile as bringup ran it, overrides applied\n"
            + yaml.safe_dump(snapshot, sort_keys=False))

    def params_file(self, spec: NodeSpec) -> Path:
        return self.run_dir / "params" / f"{spec.name}.yaml"

    def command(self, spec: NodeSpec) -> list[str]:
        """The command line of a node: `python -m MODULE ARGS [--ros-args --params-file F]`."""
        if spec.command is not None:
            return [*spec.command, *spec.args]
        cmd = [self.python, "-m", spec.module, *spec.args]
        if spec.ros:
            cmd += ["--ros-args", "--params-file", str(self.params_file(spec))]
        return cmd

    def domain(self) -> tuple[int, str]:
        """The graph's ROS domain and where it comes from: the profile (or --domain / --set
        ros_domain_id), else the environment's ROS_DOMAIN_ID, else ROS's default 0."""
        if self.profile.ros_domain_id is not None:
            return self.profile.ros_domain_id, "the profile's ros_domain_id"
        text = os.environ.get("ROS_DOMAIN_ID", "")
        if not text:
            return 0, "ROS's default: neither the profile nor ROS_DOMAIN_ID sets one"
        if not text.isdigit() or not 0 <= int(text) <= 232:
            raise ValueError(f"ROS_DOMAIN_ID={text!r} of the environment is not 0..232")
        return int(text), "the environment's ROS_DOMAIN_ID"

    def user_profiles_file(self, spec: NodeSpec | None = None) -> str:
        """The Fast DDS profiles file the user gave (environment, profile or node env), or ''."""
        env = {**os.environ, **self.profile.env, **(spec.env if spec else {})}
        return next((env[v] for v in PROFILES_FILE_VARIABLES if env.get(v)), "")

    def environment(self, spec: NodeSpec | None = None) -> dict[str, str]:
        """os.environ, then the profile's ROS settings and env, then the node's env (None: the
        environment of the graph's own ROS queries). With LOCALHOST discovery and no profiles
        file of the user's, the loopback-only Fast DDS profile, which decides discovery itself
        (the rmw's LOCALHOST mode would add a wildcard locator)."""
        env = dict(os.environ)
        env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = self.profile.discovery_range
        env["ROS_DOMAIN_ID"] = str(self.domain()[0])
        env["PYTHONUNBUFFERED"] = "1"  # lines arrive as they are printed
        env.setdefault("RCUTILS_LOGGING_BUFFERED_STREAM", "1")  # line-buffered ROS logging
        env.setdefault("ROS_LOG_DIR", str(self.run_dir / "logs" / "ros"))
        env.update(self.profile.env)
        env.update(spec.env if spec else {})
        if self.profile.discovery_range == "LOCALHOST" and not self.user_profiles_file(spec):
            env.update(dict.fromkeys(PROFILES_FILE_VARIABLES, str(LOCALHOST_PROFILE)))
            env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "SYSTEM_DEFAULT"
        return env

    def exclusive_names(self) -> list[str]:
        """ROS node names that must not be on the domain already: HAND_NODES if this graph
        starts a controller or an actuator, LEARNER_NODES if it starts a learner (the part of a
        split graph on the learner's host does not look for the robot PC's env node)."""
        roles = {spec.role for spec in self.profile.nodes if spec.ros}
        return ([*HAND_NODES] if roles & {"controller", "actuator"} else []) + \
            ([*LEARNER_NODES] if "learning" in roles else [])

    def occupied(self) -> list[str]:
        """exclusive_names() already on the graph's domain (`python -m bringup.domain_check`,
        with the environment the nodes get); [] for a graph without ROS nodes."""
        names = self.exclusive_names()
        if not names:
            return []
        result = subprocess.run(
            [self.python, "-m", "bringup.domain_check", "--wait", str(DOMAIN_CHECK_WAIT),
             *names], env=self.environment(), capture_output=True, text=True,
            timeout=DOMAIN_CHECK_WAIT + 60, check=False)
        if result.returncode not in (0, 1):
            raise RuntimeError(f"the domain check failed (exit {result.returncode}): "
                               f"{result.stderr.strip()[-500:]}")
        return result.stdout.split()

    def network_notes(self) -> list[str]:
        """What the graph exposes to the network, for the start of the run."""
        user_file = self.user_profiles_file()
        if self.profile.discovery_range == "SUBNET":
            return ["WARNING: discovery SUBNET: DDS here has no authentication or encryption; "
                    "any host of the subnet can read every topic and command the hand "
                    "(docs/hardware.md, Network exposure)"]
        if self.profile.discovery_range != "LOCALHOST":
            return []
        if user_file:
            return [f"Fast DDS profiles file {user_file} (yours): bringup's loopback-only "
                    f"{LOCALHOST_PROFILE.name} is not applied"]
        return [f"transport: UDP on 127.0.0.1 and shared memory only ({LOCALHOST_PROFILE})"]

    # ---- output ---------------------------------------------------------------------------
    def say(self, text: str) -> None:
        """A line of the supervisor's own, `[bringup] text`, also into logs/bringup.log with the
        local time."""
        self._emit("bringup", text, self._log, f"{time.strftime('%H:%M:%S')} {text}")

    def _emit(self, name: str, line: str, log: IO[str] | None, log_line: str = "") -> None:
        with self._lock:
            if log is not None and not log.closed:
                log.write((log_line or line) + "\n")
                log.flush()
            try:
                self.out.write(f"[{name}] {line}\n")
                self.out.flush()
            except (BrokenPipeError, ValueError):  # nobody reads our output any more
                pass

    def _read(self, proc: Process) -> None:
        for raw in proc.popen.stdout:
            self._emit(proc.spec.name, raw.decode("utf-8", "replace").rstrip("\r\n"), proc.log)

    # ---- running --------------------------------------------------------------------------
    def run(self) -> int:
        """Start the graph, supervise it, shut it down in order; 0, 1 if a critical node
        failed (or the exit_when node exited non-zero), 2 if its domain is taken."""
        try:
            domain, source = self.domain()
        except ValueError as e:
            print(f"bringup: error: {e}", file=sys.stderr)
            return 2
        if self.profile.discovery_range == "SUBNET" and source.startswith("ROS's default"):
            print("bringup: error: discovery SUBNET on ROS's default domain 0, where every graph "
                  "of the network that chose none runs: give the domain (--domain ID, the same "
                  "on every host of this graph)", file=sys.stderr)
            return 2
        self.prepare()
        self.say(f"profile {self.profile.name}: {len(self.procs)} processes, ROS_DOMAIN_ID "
                 f"{domain} ({source}), discovery {self.profile.discovery_range}, run folder "
                 f"{self.run_dir}")
        if self.profile.elsewhere:
            self.say(f"part of the graph: {', '.join(self.profile.elsewhere)} run(s) on another "
                     "host" + ("" if self.profile.exit_when else
                               "; this part has no end of its own: it runs until Ctrl-C"))
        for note in self.network_notes():
            self.say(note)
        others = self.occupied()
        if others:
            self._refuse(f"ROS domain {domain} already has {', '.join(others)}: another graph "
                         "runs there, and two graphs on one domain command each other's hand; "
                         "stop it or choose another domain (--domain N)")
            return 2
        old = {s: signal.signal(s, self._on_signal)
               for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
        try:
            if _prctl is None:
                self.say(f"WARNING: no parent-death signal on {sys.platform}: if bringup is "
                         "killed, its nodes keep running")
            for proc in self.procs:
                if self._signals or self._check() or not self._start(proc):
                    break
            else:
                self._supervise()
            if self._signals:
                self.say(f"received {signal.Signals(self._signals[0]).name}: shutting down")
            self._shutdown()
        finally:
            for s, handler in old.items():
                signal.signal(s, handler)
        self._summary()
        return 1 if self._failed else 0

    def _refuse(self, text: str) -> None:
        """Not starting at all: `bringup: error: text` on stderr and in logs/bringup.log."""
        print(f"bringup: error: {text}", file=sys.stderr)
        with self._lock:
            self._log.write(f"{time.strftime('%H:%M:%S')} error: {text}\n")
            self._log.close()

    def _on_signal(self, signum: int, frame: object) -> None:
        self._signals.append(signum)  # the main loop acts on it

    def _start(self, proc: Process) -> bool:
        """Start one node; False if that ends the graph (a critical node that cannot start)."""
        if threading.current_thread() is not threading.main_thread():
            raise RuntimeError("nodes are started from the main thread: the parent-death signal "
                               "fires when the thread that forked a node ends")
        spec = proc.spec
        cmd = self.command(spec)
        if spec.ready_file is not None and os.path.lexists(spec.ready_file):
            os.unlink(spec.ready_file)  # from an earlier start of this run
        proc.log = (self.run_dir / "logs" / f"{spec.name}.log").open("a", encoding="utf-8")
        proc.log.write(f"# {time.strftime('%Y-%m-%d %H:%M:%S')} {' '.join(cmd)}\n")
        try:
            proc.popen = subprocess.Popen(cmd, env=self.environment(spec), stdin=subprocess.DEVNULL,
                                          stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                          start_new_session=True,
                                          preexec_fn=_die_with_parent(os.getpid()))
        except (OSError, subprocess.SubprocessError) as e:  # the latter: from preexec_fn
            proc.start_error = str(e)
            self._report(f"cannot start {spec.name}: {e}", fatal=spec.critical)
            return not spec.critical
        proc.reader = threading.Thread(target=self._read, args=(proc,), daemon=True)
        proc.reader.start()
        self.say(f"started {spec.name} ({spec.role}{', critical' if spec.critical else ''}) "
                 f"pid {proc.popen.pid}: {' '.join(cmd)}")
        return self._wait_ready(proc)

    def _wait_ready(self, proc: Process) -> bool:
        """Wait for the node's `ready_file` (if it has one) before the next node starts; False
        if that ends the graph (a critical node neither ready in READY_TIMEOUT s nor alive)."""
        ready = proc.spec.ready_file
        if ready is None:
            return True
        deadline = time.monotonic() + READY_TIMEOUT
        while not os.path.exists(ready):
            if self._signals or not proc.alive():  # _check reports a death
                return True
            if time.monotonic() > deadline:
                self._report(f"{proc.spec.name} did not make {ready} in {READY_TIMEOUT:.0f} s",
                             fatal=proc.spec.critical)
                return not proc.spec.critical
            time.sleep(POLL)
        self.say(f"{proc.spec.name} is ready ({ready})")
        return True

    def _supervise(self) -> None:
        """Wait for a signal, a critical death, the exit_when node, or no process left."""
        while not self._signals and not self._check():
            if not any(p.alive() for p in self.procs):
                self.say("every process has exited")
                return
            time.sleep(POLL)

    def _check(self) -> bool:
        """Handle processes that exited on their own; True if the graph must shut down."""
        end = False
        exit_node = self.profile.exit_when.node if self.profile.exit_when else None
        for proc in self.procs:
            if (proc.popen is None or proc.died_running or proc.signals
                    or proc.popen.poll() is None):
                continue
            proc.died_running = True
            code, name = proc.popen.returncode, proc.spec.name
            if name == exit_node and code == 0:
                self.say(f"{name} finished (exit 0): the main job is done, shutting down")
                end = True
            elif name == exit_node or proc.spec.critical:
                end = True
                self._report(f"critical node {name} died ({proc.describe_exit()})", fatal=True)
            else:
                self._report(f"non-critical node {name} died ({proc.describe_exit()}); the graph "
                             "keeps running without it (not restarted)", fatal=False)
        return end

    def _report(self, text: str, fatal: bool) -> None:
        """A warning, or for a fatal failure a loud banner and a non-zero exit code."""
        if not fatal:
            self.say(f"WARNING: {text}")
            return
        self._failed = True
        bar = "!" * 72
        for line in (bar, f"FATAL: {text}", "shutting the graph down in order", bar):
            self.say(line)

    # ---- shutdown -------------------------------------------------------------------------
    def _shutdown(self) -> None:
        by_name = {p.spec.name: p for p in self.procs}
        for stage in self.profile.shutdown_stages():
            procs = [by_name[s.name] for s in stage if by_name[s.name].alive()]
            if procs:
                self.say(f"stopping {stage[0].role}: {', '.join(p.spec.name for p in procs)}")
                self._stop_stage(procs)
        for proc in self.procs:
            self._reap(proc)

    def _stop_stage(self, procs: list[Process]) -> None:
        timeout = max(self.profile.stop_timeout(p.spec) for p in procs)
        for sig in ESCALATION:
            alive = [p for p in procs if p.alive()]
            if not alive:
                return
            if sig != signal.SIGINT:
                self.say(f"{', '.join(p.spec.name for p in alive)} still running: sending "
                         f"{sig.name}" + ("; it may not have made its hardware safe"
                                          if alive[0].spec.role == "actuator" else ""))
            for proc in alive:
                proc.signals.append(sig.name)
                _signal_group(proc.popen.pid, sig)
            seen = len(self._signals)
            deadline = time.monotonic() + (KILL_WAIT if sig == signal.SIGKILL else timeout)
            while (any(p.alive() for p in alive) and time.monotonic() < deadline
                   and len(self._signals) == seen):
                time.sleep(POLL)
            if len(self._signals) > seen:
                self.say("signal received again: hurrying this stage")

    def _reap(self, proc: Process) -> None:
        """Kill what is left of the process's group, wait for its output, close its log."""
        if proc.popen is None:
            if proc.log is not None:
                proc.log.close()
            return
        if proc.popen.poll() is not None and _signal_group(proc.popen.pid, signal.SIGKILL):
            self.say(f"killed processes {proc.spec.name} left behind")
        if proc.reader is not None:
            proc.reader.join(KILL_WAIT)
        with self._lock:
            proc.log.close()

    def _summary(self) -> None:
        width = max(len(p.spec.name) for p in self.procs)
        self.say("summary:")
        for p in self.procs:
            self.say(f"  {p.spec.name:<{width}}  {p.spec.role:<10}  {p.describe_exit()}")
        self.say(f"run folder: {self.run_dir}")
        with self._lock:
            self._log.close()


def _die_with_parent(parent: int) -> Callable[[], None] | None:
    """A preexec_fn (run in the child between fork and exec) that makes the kernel send the
    child PARENT_DEATH_SIGNAL when the supervisor dies; None where Linux's prctl is missing.

    It only calls prctl, getppid and kill (no imports, no locks: other threads of the
    supervisor may hold those at the fork). If the supervisor died before prctl took effect,
    the child is reparented already and signals itself.
    """
    if _prctl is None:
        return None

    def preexec() -> None:
        if _prctl(PR_SET_PDEATHSIG, ctypes.c_ulong(PARENT_DEATH_SIGNAL), ctypes.c_ulong(0),
                  ctypes.c_ulong(0), ctypes.c_ulong(0)) != 0:
            raise OSError(ctypes.get_errno(), "prctl(PR_SET_PDEATHSIG) failed")
        if os.getppid() != parent:
            os.kill(os.getpid(), PARENT_DEATH_SIGNAL)

    return preexec


def _signal_group(pgid: int, sig: int) -> bool:
    """Send `sig` to a process group; False if the group is gone."""
    try:
        os.killpg(pgid, sig)
    except ProcessLookupError:
        return False
    except PermissionError:  # a zombie leader of an otherwise empty group (macOS)
        return False
    return True
