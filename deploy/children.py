"""The run's child processes: started with PR_SET_PDEATHSIG, logged, checked, stopped by PID.

Each child gets PR_SET_PDEATHSIG (so none outlives the supervisor, even a SIGKILLed one) and
its own process group (a Ctrl-C in the terminal reaches the supervisor only, which stops the
children in order); its stderr goes to a log file whose tail names a failure.
"""

from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

from deploy.pki import role_of_robot

PR_SET_PDEATHSIG = 1


class SupervisorError(RuntimeError):
    """A child failed or never came up; the message names it and quotes its error."""


def role_of(name: str) -> str:
    """The role (certificate common name) of a child: ``agent 3`` -> ``robot-3``."""
    kind, _, ident = name.partition(" ")
    if kind == "router":
        return f"router-{ident}"
    return role_of_robot(int(ident)) if kind == "agent" else kind


def die_with_parent() -> None:
    """In the child, before exec: SIGKILL me when my parent dies."""
    libc = ctypes.CDLL("libc.so.6", use_errno=True)
    libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    os.setpgrp()  # a Ctrl-C in the terminal reaches the supervisor only; it stops us in order


@dataclass
class Child:
    name: str
    argv: list[str]
    process: subprocess.Popen[bytes]
    log_path: Path

    def error_tail(self, lines: int = 6) -> str:
        try:
            text = self.log_path.read_text(errors="replace").strip().splitlines()
        except OSError:
            return ""
        return "\n".join(text[-lines:])


class Children:
    """Every process the supervisor started, in order; ``killed`` holds the PIDs it killed."""

    def __init__(self, log_dir: Path, announce: Callable[[str], None]) -> None:
        self.log_dir, self.announce = log_dir, announce
        self.started: list[Child] = []
        self.killed: set[int] = set()

    def __iter__(self) -> Iterator[Child]:
        return iter(self.started)

    def __len__(self) -> int:
        return len(self.started)

    def popen(self, name: str, argv: list[str]) -> Child:
        log_path = self.log_dir / f"{name.replace(' ', '-')}.log"
        with open(log_path, "wb") as log_file:
            process = subprocess.Popen(
                argv, stdout=subprocess.DEVNULL, stderr=log_file, stdin=subprocess.DEVNULL, preexec_fn=die_with_parent
            )
        child = Child(name, argv, process, log_path)
        self.started.append(child)
        self.announce(f"  started {name} (pid {process.pid})")
        return child

    def named(self, name: str) -> Child | None:
        """The latest child of that name (a restarted agent's newest process)."""
        return next((c for c in reversed(self.started) if c.name == name), None)

    def agent(self, robot: int) -> Child | None:
        return self.named(f"agent {robot}")

    def kill(self, child: Child) -> None:
        """SIGKILL ``child`` and reap it; its exit is then no failure."""
        child.process.send_signal(signal.SIGKILL)
        child.process.wait()
        self.killed.add(child.process.pid)

    def check(self) -> None:
        """Raise for the first child that exited with an error (exit 0 is a finished child)."""
        for child in self.started:
            code = child.process.poll()
            if code is not None and code != 0 and child.process.pid not in self.killed:
                raise SupervisorError(
                    f"{child.name} (pid {child.process.pid}) exited with status {code}:\n"
                    f"{child.error_tail() or '(no output)'}"
                )

    def stop(self) -> None:
        """Stop every child still running: SIGTERM, then SIGKILL after 5 s, by PID."""
        for child in self.started:
            if child.process.poll() is None:
                child.process.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + 5.0
        for child in self.started:
            try:
                child.process.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                child.process.kill()
                child.process.wait()
