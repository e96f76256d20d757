"""Who is alive in a run, as the supervisor sees it: the processes' liveliness tokens.

Every process declares ``alive/<role>``; the watch keeps the set of live names, how often
each appeared (a restarted agent appears again) and the changes since they were last taken,
and waits on them without sleeps.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

from deploy.children import Children, SupervisorError
from protocol.keys import Keys


class LivelinessWatch:
    """The live names (``recorder``, ``world``, ``robot/3``) of a run, updated by its bus."""

    def __init__(self, keys: Keys, changed: threading.Condition, children: Children) -> None:
        self.prefix = keys.alive("")
        self.changed, self.children = changed, children
        self.alive: set[str] = set()
        self.appearances: dict[str, int] = {}
        self.changes: list[tuple[str, bool]] = []

    def on_liveliness(self, key: str, alive: bool) -> None:
        """The bus's callback (under the bus lock)."""
        name = key[len(self.prefix) :].strip("/")
        (self.alive.add if alive else self.alive.discard)(name)
        if alive:
            self.appearances[name] = self.appearances.get(name, 0) + 1
        self.changes.append((name, alive))
        self.changed.notify_all()

    def take_changes(self) -> list[tuple[str, bool]]:
        with self.changed:
            changes, self.changes = self.changes, []
        return changes

    def wait_until(self, done: Callable[[], bool], failure: Callable[[], str], timeout_s: float) -> None:
        """Wait on liveliness changes until ``done()``; SupervisorError(failure()) after timeout_s
        (or at once, for a child that failed)."""
        deadline = time.monotonic() + timeout_s
        with self.changed:
            while not done():
                self.children.check()
                if time.monotonic() > deadline:
                    raise SupervisorError(failure())
                self.changed.wait(0.1)

    def wait_alive(self, names: set[str], timeout_s: float) -> None:
        def failure() -> str:
            missing = sorted(names - self.alive)
            tails = [
                f"{c.name}: {c.error_tail(3) or '(no output)'}"
                for c in self.children
                if c.name.replace("agent ", "robot/") in missing
            ]
            return "\n".join([f"no liveliness from {', '.join(missing)} within {timeout_s:.0f} s", *tails])

        self.wait_until(lambda: names <= self.alive, failure, timeout_s)

    def wait_reappeared(self, name: str, seen: int, timeout_s: float) -> None:
        """Until ``name`` has appeared more than ``seen`` times (a restarted process is up)."""
        self.wait_until(
            lambda: self.appearances.get(name, 0) > seen,
            lambda: f"restarted {name.replace('robot/', 'agent ')} showed no liveliness within {timeout_s:.0f} s",
            timeout_s,
        )
