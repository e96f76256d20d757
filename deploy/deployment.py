"""A deployment file: which host runs which processes of a run, and how they start.

    [deployment]
    name = "three-hosts"            # optional
    port = 7447                     # the port of every host's router (netns: a free one)
    address = "10.0.0.10"           # this machine (the supervisor's router), for ssh and manual hosts

    [[host]]
    name = "base"
    start = "netns"                 # netns | ssh | manual
    world = true
    recorder = true

    [[host]]
    name = "left"
    start = "ssh"
    address = "10.0.0.11"           # where its router listens (ssh, manual: required)
    ssh = "robot@10.0.0.11"         # ssh: the login (default: the address)
    python = "/opt/formations/.venv/bin/python"   # ssh, manual: the Python with this project
    robots = [0, 1]

Each host has its own zenoh router (``python -m deploy.router``); the hosts'
routers link to the supervisor's router over mutual TLS; a host's processes
are clients of its router.  ``netns`` makes a network namespace on this
machine for the host (tests, demos; root), ``ssh`` copies the host's identity
directories with ``scp`` and runs the same commands over ``ssh``, ``manual``
prints the exact commands for that host and waits for the processes'
liveliness.  Every robot of the scenario runs on exactly one host, as do the
world and the recorder; the world and the recorder run on a ``netns`` or
``ssh`` host (the supervisor watches their processes).
"""

from __future__ import annotations

import ipaddress
import re
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from deploy.scenario import ScenarioError

STARTS = ("netns", "ssh", "manual")
HOST_NAME = re.compile(r"^[a-z][a-z0-9-]{0,14}$")
HOST_KEYS = {"name", "start", "address", "ssh", "python", "robots", "world", "recorder"}
DEPLOYMENT_KEYS = {"name", "port", "address"}


class DeploymentError(ScenarioError):
    """A deployment file that cannot be used; the message names the file, the field and the fix."""


@dataclass(frozen=True)
class Host:
    name: str
    start: str
    address: str | None = None
    ssh: str | None = None
    python: str = "python3"
    """The Python that imports this project on the host (ssh, manual)."""
    robots: tuple[int, ...] = ()
    world: bool = False
    recorder: bool = False

    def processes(self) -> list[str]:
        """The supervisor's names of the processes on this host."""
        return [
            *(["recorder"] if self.recorder else []),
            *(f"agent {r}" for r in self.robots),
            *(["world"] if self.world else []),
        ]


@dataclass(frozen=True)
class Deployment:
    path: Path
    hosts: tuple[Host, ...]
    name: str = "deployment"
    port: int = 7447
    address: str | None = None
    """This machine's address, where the ssh and manual hosts' routers reach the supervisor."""
    placement: dict[str, Host] = field(default_factory=dict)
    """process name (``world``, ``recorder``, ``agent <id>``) -> its host."""

    def host_of(self, process: str) -> Host:
        return self.placement[process]

    def uses_netns(self) -> bool:
        return any(h.start == "netns" for h in self.hosts)

    def uses_manual(self) -> bool:
        return any(h.start == "manual" for h in self.hosts)


def _fail(path: Path, where: str, problem: str, fix: str) -> DeploymentError:
    return DeploymentError(f"{path}: {where}: {problem}; {fix}")


def load_deployment(path: Path, robots: Sequence[int]) -> Deployment:
    """Parse and validate ``path`` for a scenario with these robot ids."""
    try:
        data = tomllib.loads(path.read_text())
    except OSError as error:
        raise DeploymentError(f"{path}: cannot read the deployment file ({error.strerror})") from None
    except tomllib.TOMLDecodeError as error:
        raise _fail(path, "TOML", str(error), "fix the syntax") from None
    unknown = set(data) - {"deployment", "host"}
    if unknown:
        raise _fail(path, f"[{sorted(unknown)[0]}]", "unknown section", "use [deployment] and [[host]]")
    meta: dict[str, Any] = data.get("deployment", {})
    for key in set(meta) - DEPLOYMENT_KEYS:
        raise _fail(path, f"deployment.{key}", "unknown field", f"known: {', '.join(sorted(DEPLOYMENT_KEYS))}")
    port = meta.get("port", 7447)
    if not isinstance(port, int) or isinstance(port, bool) or not 1 <= port <= 65535:
        raise _fail(path, "deployment.port", f"{port!r} is not a port", "give an integer 1-65535")
    name = meta.get("name", path.stem)
    if not isinstance(name, str):
        raise _fail(path, "deployment.name", f"{name!r} is not a string", 'write name = "..."')
    address = meta.get("address")
    if address is not None:
        try:
            ipaddress.ip_address(address)
        except ValueError:
            raise _fail(
                path,
                "deployment.address",
                f"{address!r} is not an IP address",
                "give this machine's address, e.g. 10.0.0.10",
            ) from None
    tables = data.get("host", [])
    if not isinstance(tables, list) or not tables:
        raise _fail(path, "[[host]]", "no hosts", "add one [[host]] table per machine")
    hosts = tuple(_host(path, k, table) for k, table in enumerate(tables))
    names = [h.name for h in hosts]
    for h in hosts:
        if names.count(h.name) > 1:
            raise _fail(path, f"host {h.name!r}", "named twice", "give every host its own name")
    placement: dict[str, Host] = {}
    for h in hosts:
        for process in h.processes():
            if process in placement:
                raise _fail(
                    path,
                    f"host {h.name!r}",
                    f"{process} is also on host {placement[process].name!r}",
                    "place every process on one host",
                )
            placement[process] = h
    for process in ["world", "recorder", *(f"agent {r}" for r in robots)]:
        if process not in placement:
            what = "robots" if process.startswith("agent") else process
            raise _fail(
                path,
                "[[host]]",
                f"no host runs {process}",
                f"add it to a host's {what}" + (" list" if what == "robots" else " = true"),
            )
    extra = sorted(set(placement) - {"world", "recorder", *(f"agent {r}" for r in robots)})
    if extra:
        raise _fail(
            path,
            f"host {placement[extra[0]].name!r}",
            f"{extra[0]} is not in the scenario's team",
            f"the team's robots are {', '.join(map(str, robots))}",
        )
    for process in ("world", "recorder"):
        if placement[process].start == "manual":
            raise _fail(
                path,
                f"host {placement[process].name!r}",
                f"the {process} on a manual host",
                "run the world and the recorder on a netns or ssh host",
            )
    return Deployment(path, hosts, name, port, address, placement)


def _host(path: Path, k: int, table: Any) -> Host:
    where = f"host {k + 1}"
    if not isinstance(table, dict):
        raise _fail(path, where, "not a table", "write [[host]] tables")
    name = table.get("name")
    if not isinstance(name, str) or not HOST_NAME.match(name):
        raise _fail(
            path,
            f"{where}.name",
            f"{name!r} is not a host name",
            "1-15 lower-case letters, digits and '-', starting with a letter",
        )
    where = f"host {name!r}"
    for key in sorted(set(table) - HOST_KEYS):
        raise _fail(path, f"{where}.{key}", "unknown field", f"known: {', '.join(sorted(HOST_KEYS))}")
    start = table.get("start")
    if start not in STARTS:
        raise _fail(path, f"{where}.start", f"{start!r} is not a start method", f"use one of {', '.join(STARTS)}")
    address = table.get("address")
    if address is not None:
        if not isinstance(address, str):
            raise _fail(path, f"{where}.address", f"{address!r} is not an address", 'write address = "10.0.0.11"')
        try:
            ipaddress.ip_address(address)
        except ValueError:
            raise _fail(
                path,
                f"{where}.address",
                f"{address!r} is not an IP address",
                "give the address its router listens on, e.g. 10.0.0.11",
            ) from None
    if start != "netns" and address is None:
        raise _fail(path, f"{where}.address", "missing", f"a {start} host needs the address its router listens on")
    if start == "netns" and address is not None:
        raise _fail(path, f"{where}.address", "a netns host's address is assigned", "drop the address")
    ssh = table.get("ssh")
    if ssh is not None and (start != "ssh" or not isinstance(ssh, str)):
        raise _fail(path, f"{where}.ssh", 'only for start = "ssh", as a string', 'write ssh = "user@host"')
    python = table.get("python", "python3")
    if start == "netns" and "python" in table:
        raise _fail(path, f"{where}.python", "a netns host runs this machine's Python", "drop the python")
    if not isinstance(python, str) or not python:
        raise _fail(path, f"{where}.python", f"{python!r} is not a path", 'write python = "python3"')
    robots = table.get("robots", [])
    if not isinstance(robots, list) or not all(
        isinstance(r, int) and not isinstance(r, bool) and r >= 0 for r in robots
    ):
        raise _fail(path, f"{where}.robots", f"{robots!r} is not a list of robot ids", "write robots = [0, 1]")
    flags = {}
    for key in ("world", "recorder"):
        value = table.get(key, False)
        if not isinstance(value, bool):
            raise _fail(path, f"{where}.{key}", f"{value!r} is not true or false", f"write {key} = true")
        flags[key] = value
    return Host(name, start, address, ssh, python, tuple(robots), flags["world"], flags["recorder"])
