"""Link faults: latency with jitter, drops, burst loss (Gilbert-Elliott), duplication, reordering.

A link is sender -> receiver (robot ids, ``*`` wildcards).  The fate of the
message a sender publishes at tick t on a link is a pure function of
(seed, sender, receiver, t): drawn from generators keyed by them, never by
arrival order, so a lockstep run with faults is reproducible to the bit, in
one process or many.  Units: ticks in lockstep, milliseconds in realtime.

Faults act on the links between robots (a leader's ``state`` to its
followers): a robot's own sense and motor commands are its on-board I/O.
"""

from __future__ import annotations

import fnmatch
import math
from dataclasses import dataclass, field

import numpy as np

FOREVER = 1e12
"""``until_s`` of a fault that lasts to the end (finite, so that it survives JSON)."""
BLOCK = 256
"""Ticks of uniforms drawn at once per link."""
DRAWS = 6
"""Uniforms per message: drop, burst transition, jitter, duplicate, reorder, reorder extra."""


@dataclass(frozen=True)
class FaultRule:
    """Faults on the links matching sender -> receiver, active for from_s <= t < until_s.

    ``latency`` and ``jitter`` (uniform in [-jitter, +jitter]) are in ticks in
    lockstep and in milliseconds in realtime.  ``burst_enter``/``burst_exit``
    are the Gilbert-Elliott transition probabilities per message (good to bad,
    bad to good); every message sent in the bad state is lost.  ``reorder``
    delays a message by 1-3 extra units so that a newer one overtakes it.
    """

    sender: str = "*"
    receiver: str = "*"
    from_s: float = 0.0
    until_s: float = FOREVER
    drop: float = 0.0
    latency: float = 0.0
    jitter: float = 0.0
    burst_enter: float = 0.0
    burst_exit: float = 1.0
    duplicate: float = 0.0
    reorder: float = 0.0

    def __post_init__(self) -> None:
        for name in ("from_s", "until_s", "latency", "jitter"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"fault {name} must be finite, got {getattr(self, name)}")
        for name in ("drop", "burst_enter", "burst_exit", "duplicate", "reorder"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"fault {name} is a probability in [0, 1], got {value}")
        for name in ("latency", "jitter"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"fault {name} must be >= 0, got {getattr(self, name)}")
        if not self.from_s < self.until_s:
            raise ValueError(f"fault window from_s={self.from_s} must be before until_s={self.until_s}")

    def matches(self, sender: int | str, receiver: int | str) -> bool:
        return fnmatch.fnmatchcase(str(sender), self.sender) and fnmatch.fnmatchcase(str(receiver), self.receiver)

    def active(self, t_s: float) -> bool:
        return self.from_s <= t_s < self.until_s

    def describe(self) -> str:
        parts = [
            f"{k}={v:g}"
            for k, v in (
                ("drop", self.drop),
                ("latency", self.latency),
                ("jitter", self.jitter),
                ("burst_enter", self.burst_enter),
                ("duplicate", self.duplicate),
                ("reorder", self.reorder),
            )
            if v
        ]
        until = "end" if self.until_s >= FOREVER else f"{self.until_s:g} s"
        return f"robot {self.sender} -> robot {self.receiver}, {self.from_s:g} s to {until}: " + (
            ", ".join(parts) or "no fault"
        )


@dataclass(frozen=True)
class Fate:
    """What happens to one message: delivered after ``delay`` (ticks or ms), or lost."""

    delivered: bool
    delay: float = 0.0
    duplicated: bool = False
    burst: bool = False
    reordered: bool = False


DELIVERED = Fate(True)


@dataclass
class LinkSchedule:
    """The fate of every message on one link (sender -> receiver) of one run."""

    seed: int
    sender: int
    receiver: int
    rules: tuple[FaultRule, ...]
    dt: float
    integer_delays: bool = True
    _blocks: dict[int, np.ndarray] = field(default_factory=dict, repr=False)
    _bad: list[bool] = field(default_factory=list, repr=False)

    def max_delay(self) -> float:
        return max((r.latency + r.jitter + (3 if r.reorder else 0) for r in self.rules), default=0.0)

    def _uniforms(self, tick: int) -> np.ndarray:
        block = tick // BLOCK
        draws = self._blocks.get(block)
        if draws is None:
            rng = np.random.default_rng([self.seed, 0xFA17, self.sender, self.receiver, block])
            draws = rng.random((BLOCK, DRAWS))
            self._blocks[block] = draws
        row: np.ndarray = draws[tick % BLOCK]
        return row

    def _in_burst(self, tick: int) -> bool:
        """The Gilbert-Elliott state at ``tick``, advanced message by message from tick 0."""
        while len(self._bad) <= tick:
            k = len(self._bad)
            previous = self._bad[-1] if self._bad else False
            rules = self._active(k)
            enter = max((r.burst_enter for r in rules), default=0.0)
            leave = min((r.burst_exit for r in rules), default=1.0)
            u = float(self._uniforms(k)[1])
            self._bad.append(u >= leave if previous else u < enter)
        return self._bad[tick]

    def _active(self, tick: int) -> list[FaultRule]:
        t_s = tick * self.dt
        return [r for r in self.rules if r.active(t_s)]

    def fate(self, tick: int) -> Fate:
        """The fate of the message sent at ``tick``; rules in force then add up."""
        if not self.rules:
            return DELIVERED
        rules = self._active(tick)
        burst = self._in_burst(tick)
        if not rules and not burst:
            return DELIVERED
        u = self._uniforms(tick)
        keep = math.prod(1.0 - r.drop for r in rules)
        if burst or u[0] >= keep:
            return Fate(False, burst=burst)
        latency = sum(r.latency for r in rules)
        jitter = max((r.jitter for r in rules), default=0.0)
        delay = latency + jitter * (2.0 * float(u[2]) - 1.0)
        reordered = float(u[4]) < max((r.reorder for r in rules), default=0.0)
        if reordered:
            delay += 1 + math.floor(3 * float(u[5]))
        delay = max(0.0, delay)
        if self.integer_delays:
            delay = float(round(delay))
        duplicated = float(u[3]) < max((r.duplicate for r in rules), default=0.0)
        return Fate(True, delay, duplicated, False, reordered)


def schedule_for(
    rules: tuple[FaultRule, ...],
    seed: int,
    sender: int,
    receiver: int,
    dt: float,
    integer_delays: bool = True,
) -> LinkSchedule:
    """The schedule of one link: only the rules that match it."""
    mine = tuple(r for r in rules if r.matches(sender, receiver))
    return LinkSchedule(seed, sender, receiver, mine, dt, integer_delays)


@dataclass
class LinkStats:
    """What the fault model did to one receiver's incoming messages."""

    received: int = 0
    dropped: int = 0
    burst_dropped: int = 0
    delayed: int = 0
    duplicated: int = 0
    reordered: int = 0
    stale: int = 0

    def add_fate(self, fate: Fate) -> None:
        if not fate.delivered:
            self.dropped += 1
            self.burst_dropped += int(fate.burst)
            return
        self.delayed += int(fate.delay > 0)
        self.duplicated += int(fate.duplicated)
        self.reordered += int(fate.reordered)


class LinkInbox:
    """One link's messages as the fault model delivers them, by the receiver's tick (lockstep).

    ``view(k)`` answers: is the freshest message that the model delivers by
    tick k here yet, and which is it?  The answer depends only on the schedule
    and on which messages have physically arrived, never on arrival order.
    """

    def __init__(self, schedule: LinkSchedule, stats: LinkStats) -> None:
        self.schedule, self.stats = schedule, stats
        self.window = math.ceil(schedule.max_delay()) + 1
        self.arrived: dict[int, object] = {}
        self.current_tick = -1
        self.current: object | None = None
        self._accounted = -1

    def arrive(self, tick: int, message: object) -> None:
        self.stats.received += 1
        if tick > self.current_tick:
            self.arrived[tick] = message

    def view(self, k: int) -> tuple[bool, object | None]:
        best = self.current_tick
        for t in range(k, max(self.current_tick, k - self.window - 1), -1):
            fate = self.schedule.fate(t)
            if fate.delivered and t + fate.delay <= k:
                best = t
                break
        if best > self.current_tick:
            if best not in self.arrived:
                return False, None
            self.current_tick, self.current = best, self.arrived[best]
            for t in [t for t in self.arrived if t < best]:
                del self.arrived[t]
        if self._accounted < 0:  # count from the first tick this link is read
            self._accounted = k - 1
        for t in range(self._accounted + 1, k + 1):
            self.stats.add_fate(self.schedule.fate(t))
        self._accounted = max(self._accounted, k)
        return True, self.current
