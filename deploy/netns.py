"""A run's own test hosts: every process in its own network namespace, on one bridge.

Each process gets a namespace with a veth pair to a bridge in the root
namespace; the supervisor's router listens on the bridge's address, so Zenoh
traffic between processes crosses real (virtual) links.  Packet loss is applied
by nftables inside each namespace (``numgen random``): every packet leaving a
process's namespace is dropped with probability ``loss``.  This kernel has no
netem, so there is no delay here; where ``tc qdisc ... netem`` works it could
be added the same way.  Everything is removed on exit, also after an error.
Needs root, iproute2 and nftables.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from dataclasses import dataclass, field


class NetnsError(RuntimeError):
    """The namespaces could not be made (not root, no ip or nft, ...)."""


def _run(*argv: str) -> None:
    result = subprocess.run(argv, capture_output=True, text=True)
    if result.returncode != 0:
        raise NetnsError(f"`{' '.join(argv)}` failed: {result.stderr.strip() or result.returncode}")


def _in_netns(ns: str, *argv: str) -> None:
    """Run ``argv`` inside the namespace ``ns``."""
    _run("ip", "netns", "exec", ns, *argv)


CHAINS = {"input": "in", "output": "out"}
"""The chain of each nftables hook a drop table filters."""


def _drop_table(ns: str, table: str, priority: int, matches: dict[str, list[str]]) -> None:
    """The nftables table ``table`` in ``ns``: on each hook of ``matches``, a chain (at this
    priority) that drops the packets its match selects."""
    _in_netns(ns, "nft", "add", "table", "inet", table)
    for hook, match in matches.items():
        chain = CHAINS[hook]
        _in_netns(
            ns, "nft", "add", "chain", "inet", table, chain, f"{{ type filter hook {hook} priority {priority} ; }}"
        )
        _in_netns(ns, "nft", "add", "rule", "inet", table, chain, *match, "drop")


@dataclass
class NetworkNamespaces:
    """Namespaces for named processes on 10.77.<subnet>.0/24, the bridge at .1."""

    loss: float = 0.0
    tag: str = field(default_factory=lambda: f"fm{os.getpid() % 10000}")
    subnet: int = field(default_factory=lambda: 100 + os.getpid() % 150)
    hosts: dict[str, tuple[str, str]] = field(default_factory=dict)
    """process name -> (namespace, address)."""

    def __post_init__(self) -> None:
        if not 0.0 <= self.loss < 1.0:
            raise NetnsError(f"packet loss must be in [0, 1), got {self.loss}")
        self.bridge = f"{self.tag}b"
        self._made: list[list[str]] = []

    @property
    def router_address(self) -> str:
        return f"10.77.{self.subnet}.1"

    def __enter__(self) -> NetworkNamespaces:
        if os.geteuid() != 0:
            raise NetnsError("network namespaces need root")
        for tool in ("ip", "nft"):
            if shutil.which(tool) is None:
                raise NetnsError(f"`{tool}` is not installed (apt-get install iproute2 nftables)")
        try:
            _run("ip", "link", "add", self.bridge, "type", "bridge")
            self._made.append(["ip", "link", "del", self.bridge])
            _run("ip", "addr", "add", f"{self.router_address}/24", "dev", self.bridge)
            _run("ip", "link", "set", self.bridge, "up")
        except NetnsError:
            self.close()
            raise
        return self

    def add_host(self, name: str) -> tuple[str, str]:
        """A namespace for process ``name``: (namespace, its address)."""
        if name in self.hosts:
            return self.hosts[name]
        k = len(self.hosts) + 2
        if k > 254:
            raise NetnsError("at most 253 processes on one testbed")
        ns, host_if, ns_if = f"{self.tag}-{k}", f"{self.tag}h{k}", f"{self.tag}n{k}"
        address = f"10.77.{self.subnet}.{k}"
        try:
            _run("ip", "netns", "add", ns)
            self._made.append(["ip", "netns", "del", ns])
            _run("ip", "link", "add", host_if, "type", "veth", "peer", "name", ns_if)
            self._made.append(["ip", "link", "del", host_if])
            _run("ip", "link", "set", ns_if, "netns", ns)
            _run("ip", "link", "set", host_if, "master", self.bridge)
            _run("ip", "link", "set", host_if, "up")
            _in_netns(ns, "ip", "addr", "add", f"{address}/24", "dev", ns_if)
            _in_netns(ns, "ip", "link", "set", ns_if, "up")
            _in_netns(ns, "ip", "link", "set", "lo", "up")
            if self.loss > 0:
                percent = round(self.loss * 100)
                _drop_table(
                    ns,
                    "formations",
                    0,
                    {"output": ["oifname", ns_if, "numgen", "random", "mod", "100", "<", str(percent)]},
                )
        except NetnsError:
            self.close()
            raise
        self.hosts[name] = (ns, address)
        return ns, address

    def cut(self, name: str) -> None:
        """Drop every packet into and out of ``name``'s namespace (a cut link) until ``restore``."""
        ns, _ = self.hosts[name]
        _drop_table(ns, "formations_cut", -10, {"input": ["iifname", "!=", "lo"], "output": ["oifname", "!=", "lo"]})

    def restore(self, name: str) -> None:
        """Undo ``cut``."""
        ns, _ = self.hosts[name]
        _in_netns(ns, "nft", "delete", "table", "inet", "formations_cut")

    def prefix(self, name: str) -> list[str]:
        """The command prefix that runs a program in ``name``'s namespace."""
        ns, _ = self.add_host(name)
        return ["ip", "netns", "exec", ns]

    def close(self) -> None:
        """Remove every namespace, link and the bridge (in reverse order)."""
        for argv in reversed(self._made):
            subprocess.run(argv, capture_output=True)
        self._made.clear()
        self.hosts.clear()

    def __exit__(self, *exc: object) -> None:
        self.close()
