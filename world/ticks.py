"""The world's tick loop, one for every way of running: in one process, lockstep or realtime.

Each tick: hold if asked (process faults), publish the tick (``begin_tick``),
wait for the agents' commands the way the clock says, integrate
(``end_tick``); after the last tick's commands, publish its truth
(``finish``).  What waiting means is the ``Pacer``'s: pumping the in-process
bus, waiting for every live agent (lockstep) or for the wall clock (realtime).
"""

from __future__ import annotations

from contextlib import AbstractContextManager
from typing import Protocol

from world.node import WorldNode


class Pacer(Protocol):
    """How a run waits between the steps of its world."""

    @property
    def lock(self) -> AbstractContextManager[object]:
        """Held while the world changes (the bus's callbacks run under it)."""

    def hold(self, tick: int) -> None:
        """Before ``tick`` is published (process faults are applied here)."""

    def await_commands(self, tick: int, last: bool) -> None:
        """After ``tick`` was published: until its commands are in (or the clock says go on)."""

    def after(self, tick: int) -> None:
        """After ``tick`` was integrated (progress; may raise to stop the run there)."""

    def finished(self) -> None:
        """After the last truth was published."""


def run_ticks(world: WorldNode, ticks: int, pacer: Pacer) -> None:
    """Run ``world`` from its current tick through tick ``ticks`` (whose truth ends the run)."""
    for tick in range(ticks + 1):
        pacer.hold(tick)
        with pacer.lock:
            world.begin_tick()
        last = tick == ticks
        pacer.await_commands(tick, last)
        if last:
            break
        with pacer.lock:
            world.end_tick()
        pacer.after(tick)
    with pacer.lock:
        world.finish()
    pacer.finished()
