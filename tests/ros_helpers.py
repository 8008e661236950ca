"""Helpers for integration tests over real DDS: node processes, an in-process probe node, waits.

Every wait has a generous deadline and polls a condition; nothing sleeps a fixed time.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any


def seconds(stamp: Any) -> float:
    """A builtin_interfaces/Time (a header's stamp, a /clock message's clock) in seconds."""
    return stamp.sec + 1e-9 * stamp.nanosec


def ros_env(domain_id: int, **extra: str) -> dict[str, str]:
    """Environment for a ROS process of this test: loopback discovery, the test's domain."""
    env = dict(os.environ)
    env.update(
        ROS_DOMAIN_ID=str(domain_id),
        ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
        PYTHONUNBUFFERED="1",
        OMP_NUM_THREADS="1",
    )
    env.update(extra)
    return env


def run_profile(config: Path, run: Path, sets: list[str], domain_id: int,
                timeout: float) -> subprocess.CompletedProcess:
    """`python -m bringup --config CONFIG --run-dir RUN --set ...` to its end; asserts it exited
    0 (with the tail of its output) and returns the finished process."""
    cmd = [sys.executable, "-m", "bringup", "--config", str(config), "--run-dir", str(run)]
    for item in sets:
        cmd += ["--set", item]
    result = subprocess.run(cmd, env=ros_env(domain_id), capture_output=True, text=True,
                            timeout=timeout, check=False)
    assert result.returncode == 0, result.stdout[-8000:] + result.stderr[-3000:]
    return result


def wait_until(cond: Callable[[], Any], timeout: float = 30.0, interval: float = 0.05,
               what: str = "condition") -> Any:
    """Poll `cond` until it returns something truthy; raise TimeoutError after `timeout` s."""
    deadline = time.monotonic() + timeout
    while True:
        value = cond()
        if value:
            return value
        if time.monotonic() > deadline:
            raise TimeoutError(f"timed out after {timeout:.0f} s waiting for {what}")
        time.sleep(interval)


class NodeProcess:
    """A node started as `python -m MODULE --ros-args -p k:=v ...`, stopped with SIGINT, then KILL.

    `module` may also be the path of a script (ending in `.py`), run as `python PATH`; `prefix`
    a command that execs it (e.g. `ip netns exec NS`, tests/netns.py).

    Output goes to a temporary log file whose text `output()` returns (shown when a test fails);
    `stop()` keeps the text and removes the file, so stopped processes leave nothing in /tmp.
    """

    def __init__(self, module: str, domain_id: int, params: dict[str, Any] | None = None,
                 args: list[str] | None = None, env: dict[str, str] | None = None,
                 prefix: list[str] = ()):
        self.module = module
        self._log = tempfile.NamedTemporaryFile(  # noqa: SIM115 - lives as long as the process
            "w+", prefix=Path(module).name.replace(".", "_") + "_", suffix=".log", delete=False)
        self._output: str | None = None  # the log's text once stopped
        target = [module] if module.endswith(".py") else ["-m", module]
        cmd = [*prefix, sys.executable, *target, *(args or [])]
        if params:
            cmd.append("--ros-args")
            for key, value in params.items():
                cmd += ["-p", f"{key}:={_param_text(value)}"]
        self.proc = subprocess.Popen(cmd, env=env or ros_env(domain_id), stdout=self._log,
                                     stderr=subprocess.STDOUT, start_new_session=True)

    @property
    def log_path(self) -> Path:
        return Path(self._log.name)

    def output(self) -> str:
        if self._output is not None:
            return self._output
        return self.log_path.read_text(errors="replace")

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self, sig: int = signal.SIGINT, timeout: float = 20.0) -> int:
        """Send `sig`, wait up to `timeout` s, then SIGKILL the process group; return the code."""
        if self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, sig)
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(10)
            except ProcessLookupError:
                pass
        if self._output is None:
            self._output = self.output()
            self._log.close()
            self.log_path.unlink(missing_ok=True)
        return self.proc.returncode

    def __enter__(self) -> NodeProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()
        if exc[0] is not None:
            sys.stderr.write(f"--- {self.module} output ---\n{self.output()}\n")


def _param_text(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return "[" + ",".join(_param_text(v) for v in value) + "]"
    return str(value)


class RosProbe:
    """An rclpy node of the test process in its own context and domain, spun in a thread.

    `collect(topic, type)` returns a list that fills with received messages; `call(...)` calls a
    service once it is available.
    """

    def __init__(self, domain_id: int, name: str = "test_probe"):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while self.context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception:  # shutdown races end the loop
                if not self.context.ok():
                    return
                raise

    def collect(self, topic: str, msg_type: type, qos: Any = 10) -> list:
        received: list = []
        self.node.create_subscription(msg_type, topic, received.append, qos)
        return received

    def publisher(self, topic: str, msg_type: type, qos: Any = 10, subscribers: int = 1,
                  timeout: float = 30.0):
        """A publisher, returned once `subscribers` subscriptions have matched it."""
        pub = self.node.create_publisher(msg_type, topic, qos)
        wait_until(lambda: pub.get_subscription_count() >= subscribers, timeout,
                   what=f"a subscriber on {topic}")
        return pub

    def call(self, srv_type: type, name: str, request: Any, timeout: float = 30.0,
             resend_after: float | None = None) -> Any:
        """The reply to `request`; `resend_after` for idempotent services whose server may have
        been restarted (see `call_service`)."""
        from ros_support.node import call_service

        client = self.node.create_client(srv_type, name)
        try:
            wait_until(client.service_is_ready, timeout, what=f"service {name}")
            reply = call_service(client, request, timeout, resend_after)
            if reply is None:
                raise TimeoutError(f"timed out after {timeout:.0f} s waiting for reply from {name}")
            return reply
        finally:
            self.node.destroy_client(client)

    def close(self) -> None:
        self.context.try_shutdown()
        self._thread.join(5)
        self.executor.shutdown(0)
        self.node.destroy_node()

    def __enter__(self) -> RosProbe:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
