"""What a follower holds of one leader: each message's fate, its delivery, its age and silence.

One model for both clock modes, built on protocol/faults.py's fate draws.  The
fate of the message a leader sent at tick t is ``LinkSchedule.fate(t)``; it is
delivered ``fate.delay`` later, counted from its send tick in lockstep (ticks)
and from its arrival in realtime (milliseconds on the receiver's clock).

- Lockstep (``LinkInbox``): the freshest message the model delivers by tick k,
  waited for until it has physically arrived, whatever the arrival order.
- Realtime: every arrival is drawn its fate at once; a delivered one is held
  until ``arrival + delay`` and then kept if it is fresher than the one held.

A leader is silent once nothing fresh was delivered from it for the timeout
(``silence``); a leader whose liveliness token is gone is dead (the caller's
set of gone robots): both are lost to the leader-loss policy.
"""

from __future__ import annotations

import heapq
import math
from typing import Generic, Protocol, TypeVar

from protocol.faults import LinkInbox, LinkSchedule, LinkStats


class Stamped(Protocol):
    @property
    def tick(self) -> int:
        """The tick the message was sent at."""


M = TypeVar("M", bound=Stamped)


class LeaderLink(Generic[M]):
    """One leader -> follower link as the fault model delivers it, in either clock mode."""

    def __init__(self, schedule: LinkSchedule, stats: LinkStats, lockstep: bool) -> None:
        self.schedule, self.stats, self.lockstep = schedule, stats, lockstep
        self._inbox = LinkInbox(schedule, stats) if lockstep else None
        self._in_flight: list[tuple[float, int, int, M]] = []  # (due ms, order, copies, message)
        self._order = 0
        self._latest: M | None = None
        self.arrivals = 0
        """Messages that reached this end of the link (whatever their fate)."""

    def reschedule(self, schedule: LinkSchedule) -> None:
        """The link's rules changed live (``LinkCommand``): the fates from now on are
        ``schedule``'s (whose rules agree with the old ones on every tick already drawn)."""
        self.schedule = schedule
        if self._inbox is not None:
            self._inbox.schedule = schedule
            self._inbox.window = max(self._inbox.window, math.ceil(schedule.max_delay()) + 1)

    def arrive(self, message: M, now_ms: float = 0.0) -> None:
        """A message from the leader reached this process (at ``now_ms``, realtime)."""
        self.arrivals += 1
        if self._inbox is not None:
            self._inbox.arrive(message.tick, message)
            return
        self.stats.received += 1
        fate = self.schedule.fate(message.tick)
        self.stats.add_fate(fate)
        if fate.delivered:
            self._order += 1
            copies = 2 if fate.duplicated else 1
            heapq.heappush(self._in_flight, (now_ms + fate.delay, self._order, copies, message))

    def view(self, tick: int, now_ms: float = 0.0) -> tuple[bool, M | None]:
        """(ready, the freshest message delivered by ``tick`` / ``now_ms``).

        Lockstep: not ready while the message the model delivers by ``tick`` has
        not arrived.  Realtime: always ready, with what has been delivered so far
        (None before the first).
        """
        if self._inbox is not None:
            ready, message = self._inbox.view(tick)
            return ready, message  # type: ignore[return-value]  # only M arrives here
        while self._in_flight and self._in_flight[0][0] <= now_ms:
            _, _, copies, message = heapq.heappop(self._in_flight)
            for _ in range(copies):
                if self._latest is not None and self._latest.tick >= message.tick:
                    self.stats.stale += 1
                else:
                    self._latest = message
        return True, self._latest


def fresh(message: M | None, tick: int, timeout_ticks: int) -> M | None:
    """``message`` if it is younger than the timeout at ``tick``, else None."""
    return message if message is not None and tick - message.tick < timeout_ticks else None


def silence(heard: int | None, fresh_tick: int | None, tick: int, timeout_ticks: int, silent: bool) -> tuple[int, bool]:
    """(tick last heard, silent) after looking at a leader at ``tick``.

    ``fresh_tick`` is the send tick of a fresh message delivered by now (None if
    none); a leader first looked at is heard at that tick.  A leader is silent
    once ``timeout_ticks`` have passed since it was last heard, and not silent
    from the moment it is heard again.
    """
    if fresh_tick is not None:
        return fresh_tick, False
    last = tick if heard is None else heard
    return last, silent or tick - last >= timeout_ticks
