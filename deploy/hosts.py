"""Where each process of a deployed run runs (deploy/deployment.py), and the command that
starts it there.

Every host has its own router, ``router <host>``, listening on the host's address and
linked to the supervisor's router; the host's other processes are its clients.
"""

from __future__ import annotations

import shlex
import subprocess
from pathlib import Path

from deploy.deployment import Deployment, DeploymentError, Host
from deploy.netns import NetworkNamespaces
from protocol.transport import free_tcp_endpoint

REMOTE_KEYS = ".formations"
"""On an ssh host, identities are copied under ~/.formations/<run>/<role>."""


class Placement:
    """The hosts' addresses and routers' endpoints for one run."""

    def __init__(
        self, deployment: Deployment, testbed: NetworkNamespaces | None, supervisor_address: str | None
    ) -> None:
        self.deployment, self.testbed = deployment, testbed
        if deployment.uses_netns() and testbed is None:
            raise DeploymentError(
                f"{deployment.path}: a netns host needs the network namespaces of this "
                "machine (root, iproute2, nftables)"
            )
        self.addresses: dict[str, str] = {}
        for host in deployment.hosts:
            if host.start == "netns":
                assert testbed is not None
                self.addresses[host.name] = testbed.add_host(f"host-{host.name}")[1]
            else:
                assert host.address is not None
                self.addresses[host.name] = host.address
        if testbed is not None:
            self.supervisor_address = testbed.router_address
        elif supervisor_address is not None:
            self.supervisor_address = supervisor_address
        else:
            raise DeploymentError(
                f"{deployment.path}: deployment.address: missing; the ssh and manual "
                "hosts' routers need the address of this machine"
            )
        self.endpoints = {name: f"tls/{address}:{self._port()}" for name, address in self.addresses.items()}
        self.supervisor_endpoint = f"tls/{self.supervisor_address}:{self._port()}"

    def _port(self) -> int:
        """Namespaces: a port free here (each namespace has its own ports); hosts: the file's."""
        if self.testbed is None:
            return self.deployment.port
        return int(free_tcp_endpoint().rsplit(":", 1)[1])

    def routers(self) -> list[str]:
        return [f"router {host.name}" for host in self.deployment.hosts]

    def host_of(self, process: str) -> Host:
        kind, _, rest = process.partition(" ")
        if kind == "router":
            return next(h for h in self.deployment.hosts if h.name == rest)
        return self.deployment.host_of(process)

    def all_addresses(self) -> list[str]:
        return [self.supervisor_address, *self.addresses.values()]

    def transport(self, process: str) -> list[str]:
        """A router: listen on its host, link to the supervisor's router; others: its host's router."""
        host = self.host_of(process)
        if process.startswith("router "):
            return [
                "--zmode",
                "router",
                "--no-gossip",
                "--listen",
                self.endpoints[host.name],
                "--connect",
                self.supervisor_endpoint,
            ]
        return ["--connect", self.endpoints[host.name]]

    def command(
        self, process: str, module: str, args: list[str], identity: Path | None, python: str, run: str
    ) -> list[str] | str:
        """The argv that starts ``process`` on its host, or (manual) the text to show the user."""
        host = self.host_of(process)
        keys = ["--keys", str(identity)] if identity is not None else []
        if host.start == "netns":
            assert self.testbed is not None
            return [*self.testbed.prefix(f"host-{host.name}"), python, "-m", module, *args, *keys]
        if host.start == "manual":
            return (
                f"on host {host.name} ({self.addresses[host.name]}): copy {identity} to the same path "
                f"there (scp -rp), then run\n    {host.python} -m {module} {shlex.join([*args, *keys])}"
            )
        login = host.ssh or self.addresses[host.name]
        remote = f"{REMOTE_KEYS}/{run}/{identity.name}" if identity is not None else None
        if identity is not None:  # the key goes by scp, never on a command line
            subprocess.run(
                ["ssh", "-o", "BatchMode=yes", login, "mkdir", "-p", "-m", "700", f"{REMOTE_KEYS}/{run}"],
                check=True,
                capture_output=True,
            )
            subprocess.run(
                ["scp", "-o", "BatchMode=yes", "-r", "-p", "-q", str(identity), f"{login}:{REMOTE_KEYS}/{run}/"],
                check=True,
                capture_output=True,
            )
        remote_keys = ["--keys", remote] if remote is not None else []
        # -tt: the remote process gets SIGHUP when this ssh is stopped
        return [
            "ssh",
            "-tt",
            "-o",
            "BatchMode=yes",
            login,
            "--",
            shlex.join([host.python, "-m", module, *args, *remote_keys]),
        ]
