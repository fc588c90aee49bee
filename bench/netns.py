"""Two hosts on one machine: network namespaces joined by a veth pair (Linux, root).

Used by the cross-host test (test/test_cell_across_hosts.py) and the veth latency bench
(bench/bench_veth.py).  Each side has its own loopback and one end of the veth link with a
private address; the link is the only way between them, so the DDS traffic of the nodes
started in them (``command(side, argv)``) crosses it as between two computers.  Names carry
a tag (the caller's pid by default), so two runs at once never collide; everything is
removed by ``close()``, also after a failure (use it as a context manager).
"""
from __future__ import annotations

import os
import shutil
import subprocess
from typing import Sequence

# A /30 from 10/8 unlikely to be routed anywhere here; namespaces do not see each other's
# addresses, so two pairs at once may use the same one.
ADDRESSES = ("10.213.77.1", "10.213.77.2")
PREFIX_LENGTH = 30
SIDES = ("a", "b")


def unavailable_reason() -> str | None:
    """Why namespaces cannot be made here (None: they can)."""
    if not hasattr(os, "geteuid") or os.geteuid() != 0:
        return "network namespaces need root (CAP_SYS_ADMIN); CI runs as root"
    if shutil.which("ip") is None:
        return "no `ip` command (iproute2) to make network namespaces"
    return None


def dds_env(peer_address: str | None = None) -> dict[str, str]:
    """Discovery beyond localhost for a node in a namespace, over UDP only.

    Without ``peer_address``: multicast discovery on the subnet.  With it: localhost range
    plus that static peer (unicast; for networks without multicast).  Shared memory is off
    so that no sample takes a path between the namespaces other than the link.
    """
    env = {"FASTDDS_BUILTIN_TRANSPORTS": "UDPv4"}
    if peer_address is None:
        env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "SUBNET"
        env["ROS_STATIC_PEERS"] = ""
    else:
        env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        env["ROS_STATIC_PEERS"] = peer_address
    return env


def _ip(*args: str) -> None:
    result = subprocess.run(["ip", *args], capture_output=True, text=True)
    if result.returncode != 0:
        raise RuntimeError(f"ip {' '.join(args)}: {result.stderr.strip() or result.returncode}")


class NamespacePair:
    """Namespaces ``hc<tag>a`` and ``hc<tag>b``, veth ends ``hv<tag>a``/``hv<tag>b``."""

    def __init__(self, tag: int | str | None = None) -> None:
        tag = str(os.getpid() if tag is None else tag)
        self.names = {side: f"hc{tag}{side}" for side in SIDES}
        self.links = {side: f"hv{tag}{side}" for side in SIDES}
        self.addresses = dict(zip(SIDES, ADDRESSES))
        self._made: list[str] = []

    def __enter__(self) -> "NamespacePair":
        self.create()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def create(self) -> None:
        existing = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
        try:
            for side in SIDES:
                name = self.names[side]
                # Same tag, so a leftover of an ended process of the same pid: not anyone's.
                if any(line.split()[0] == name for line in existing.splitlines() if line.strip()):
                    _ip("netns", "del", name)
                _ip("netns", "add", name)
                self._made.append(name)
            _ip("link", "add", self.links["a"], "type", "veth", "peer", "name", self.links["b"])
            for side in SIDES:
                name, link = self.names[side], self.links[side]
                _ip("link", "set", link, "netns", name)
                _ip("-n", name, "addr", "add", f"{self.addresses[side]}/{PREFIX_LENGTH}", "dev", link)
                _ip("-n", name, "link", "set", "lo", "up")
                _ip("-n", name, "link", "set", link, "up")
        except Exception:
            self.close()
            raise

    def peer_of(self, side: str) -> str:
        return self.addresses["b" if side == "a" else "a"]

    def command(self, side: str, argv: Sequence[str]) -> list[str]:
        """``argv`` run inside the namespace of ``side`` (``ip netns exec`` execs it: the
        child's pid is the command's, so signals reach it)."""
        return ["ip", "netns", "exec", self.names[side], *argv]

    def close(self) -> None:
        """Remove both namespaces (the veth pair goes with them); never raises."""
        for name in reversed(self._made):
            subprocess.run(["ip", "netns", "del", name], capture_output=True)
        self._made.clear()
