"""Two hosts on one machine: two Linux network namespaces joined by a veth pair.

Each namespace has its own loopback and one end of the veth, so processes in different
namespaces reach each other only over the veth, as two PCs over a lab network do (with Fast
DDS's shared-memory transport off: both namespaces still share /dev/shm). Making namespaces needs
root (CAP_NET_ADMIN) and iproute2's `ip`. Used by the two-host graph test and
bench/bench_action_latency.py.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess

NO_SHARED_MEMORY = {"FASTDDS_BUILTIN_TRANSPORTS": "UDPv4"}
"""environment of DDS processes in the namespaces: UDP only (Fast DDS >= 2.13 reads it), so
what two namespaces exchange crosses the veth"""


def unavailable() -> str:
    """Why namespaces cannot be made here ('' when they can)."""
    if shutil.which("ip") is None:
        return "no `ip` (iproute2)"
    if os.geteuid() != 0:
        return "not root: network namespaces need CAP_NET_ADMIN"
    return ""


class TwoHosts:
    """Namespaces `robot` and `learner` (10.231.0.1 and .2 on the veth: the same addresses in
    every pair, each pair being a network of its own, so concurrent pairs do not collide);
    deleted on exit."""

    HOSTS = ("robot", "learner")

    def __init__(self, tag: str | int | None = None):
        tag = str(os.getpid() if tag is None else tag)[-6:]
        self.ns = {h: f"mopac_{h}_{tag}" for h in self.HOSTS}
        self.veth = {h: f"mq{tag}{h[0]}" for h in self.HOSTS}
        self.address = {"robot": "10.231.0.1", "learner": "10.231.0.2"}

    def __enter__(self) -> TwoHosts:
        reason = unavailable()
        if reason:
            raise RuntimeError(f"cannot make network namespaces: {reason}")
        self.close()  # leftovers of a killed earlier run with the same tag
        robot, learner = self.HOSTS
        _ip("link", "add", self.veth[robot], "type", "veth", "peer", "name", self.veth[learner])
        for host in self.HOSTS:
            _ip("netns", "add", self.ns[host])
            _ip("link", "set", self.veth[host], "netns", self.ns[host])
            _ip("-n", self.ns[host], "addr", "add", f"{self.address[host]}/24", "dev",
                self.veth[host])
            _ip("-n", self.ns[host], "link", "set", "lo", "up")
            _ip("-n", self.ns[host], "link", "set", self.veth[host], "up")
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Delete the namespaces (and with them the veth); a process still in one keeps it."""
        for host in self.HOSTS:
            subprocess.run(["ip", "netns", "delete", self.ns[host]], capture_output=True,
                           check=False)

    def prefix(self, host: str) -> list[str]:
        """Command prefix that runs a program on `host`: `ip netns exec NS` (which execs it:
        the program keeps the pid)."""
        return ["ip", "netns", "exec", self.ns[host]]

    def veth_bytes(self, host: str) -> int:
        """Bytes `host` sent plus received on its veth so far."""
        out = _ip("-n", self.ns[host], "-s", "-j", "link", "show", self.veth[host])
        stats = json.loads(out)[0]["stats64"]
        return int(stats["rx"]["bytes"]) + int(stats["tx"]["bytes"])


def _ip(*args: str) -> str:
    result = subprocess.run(["ip", *args], capture_output=True, text=True, check=False)
    if result.returncode != 0:
        raise RuntimeError(f"ip {' '.join(args)}: {result.stderr.strip()}")
    return result.stdout
