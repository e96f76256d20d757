"""The leader link model (protocol/link.py) in both clock modes, and its silence rule."""

from __future__ import annotations

from dataclasses import dataclass

from protocol.faults import FaultRule, LinkStats, schedule_for
from protocol.link import LeaderLink, fresh, silence


@dataclass(frozen=True)
class Msg:
    tick: int


def _link(lockstep: bool, *rules: FaultRule) -> LeaderLink[Msg]:
    return LeaderLink(schedule_for(rules, 7, 0, 1, 0.05, integer_delays=lockstep), LinkStats(), lockstep)


def test_realtime_holds_a_message_for_its_delay_on_the_receivers_clock() -> None:
    link = _link(False, FaultRule(latency=100.0))
    link.arrive(Msg(0), now_ms=1000.0)
    assert link.view(0, now_ms=1099.0) == (True, None)
    assert link.view(0, now_ms=1100.0) == (True, Msg(0))
    assert link.stats.received == 1 and link.stats.delayed == 1


def test_realtime_keeps_the_freshest_and_counts_the_rest_stale() -> None:
    link = _link(False)
    link.arrive(Msg(5), now_ms=0.0)
    link.arrive(Msg(3), now_ms=1.0)  # overtaken
    assert link.view(6, now_ms=2.0) == (True, Msg(5))
    assert link.stats.stale == 1


def test_realtime_duplicates_deliver_twice_and_the_copy_is_stale() -> None:
    link = _link(False, FaultRule(duplicate=1.0))
    for tick in range(4):
        link.arrive(Msg(tick), now_ms=float(tick))
    assert link.view(4, now_ms=10.0) == (True, Msg(3))
    assert link.stats.duplicated == 4 and link.stats.stale == 4  # each second copy


def test_realtime_drops_are_never_delivered() -> None:
    link = _link(False, FaultRule(drop=1.0))
    link.arrive(Msg(0), now_ms=0.0)
    assert link.view(0, now_ms=1e9) == (True, None)
    assert link.stats.dropped == 1 and link.arrivals == 1


def test_lockstep_waits_for_the_message_due_and_not_for_a_dropped_one() -> None:
    link = _link(True, FaultRule(latency=1))
    assert link.view(0) == (True, None)  # nothing is due by tick 0
    assert link.view(1) == (False, None)  # tick 0's message is due by tick 1
    link.arrive(Msg(1))
    assert link.view(1) == (False, None)
    link.arrive(Msg(0))
    assert link.view(1) == (True, Msg(0))
    assert link.view(2) == (True, Msg(1))
    dropped = _link(True, FaultRule(drop=1.0))
    assert dropped.view(5) == (True, None)


def test_silence_starts_at_the_first_look_and_ends_when_heard() -> None:
    assert silence(None, None, 10, 5, False) == (10, False)  # first look: heard "now"
    assert silence(10, None, 14, 5, False) == (10, False)
    assert silence(10, None, 15, 5, False) == (10, True)
    assert silence(10, None, 16, 5, True) == (10, True)
    assert silence(10, 16, 16, 5, True) == (16, False)
    assert fresh(Msg(10), 14, 5) == Msg(10) and fresh(Msg(10), 15, 5) is None and fresh(None, 0, 5) is None
