"""The fault model's statistics (protocol/faults.py), each against its expected law.

Every bound is a few standard deviations of the law at a fixed seed, so the tests are
deterministic and a broken model fails them: a halved drop probability, jitter ignored,
no duplicates, no reordering, or the wrong burst law."""

from __future__ import annotations

import math

import numpy as np
import pytest

from protocol.faults import FaultRule, LinkInbox, LinkStats, schedule_for

N = 40_000


def fates(rule: FaultRule, seed: int = 7, integer_delays: bool = False, n: int = N) -> list:  # type: ignore[type-arg]
    schedule = schedule_for((rule,), seed, 0, 1, 0.05, integer_delays=integer_delays)
    return [schedule.fate(t) for t in range(n)]


def within_binomial(count: int, n: int, p: float, sigmas: float = 5.0) -> bool:
    return abs(count - n * p) <= sigmas * math.sqrt(n * p * (1 - p))


@pytest.mark.parametrize("p", [0.05, 0.2, 0.5])
def test_drop_rate_is_within_its_binomial_bound(p: float) -> None:
    lost = sum(not f.delivered for f in fates(FaultRule(drop=p)))
    assert within_binomial(lost, N, p), (lost, N * p)
    assert not within_binomial(lost, N, p / 2)  # the bound is tight enough to catch a halved p


def test_two_rules_drop_independently() -> None:
    schedule = schedule_for((FaultRule(drop=0.2), FaultRule(drop=0.25)), 3, 0, 1, 0.05)
    lost = sum(not schedule.fate(t).delivered for t in range(N))
    assert within_binomial(lost, N, 1 - 0.8 * 0.75)


def test_jitter_spreads_delays_uniformly_around_the_latency() -> None:
    delays = np.array([f.delay for f in fates(FaultRule(latency=5.0, jitter=3.0))])
    assert delays.min() >= 2.0 and delays.max() <= 8.0
    assert delays.min() < 2.01 and delays.max() > 7.99
    assert abs(delays.mean() - 5.0) < 5 * 3.0 / math.sqrt(3 * N)
    assert delays.std() == pytest.approx(3.0 / math.sqrt(3), rel=0.02)  # uniform on [-3, 3]
    counts, _ = np.histogram(delays, bins=6, range=(2.0, 8.0))
    assert all(within_binomial(int(c), N, 1 / 6) for c in counts)


def test_integer_delays_round_the_jittered_delay() -> None:
    delays = [f.delay for f in fates(FaultRule(latency=2.0, jitter=1.0), integer_delays=True)]
    values, counts = np.unique(delays, return_counts=True)
    assert values.tolist() == [1.0, 2.0, 3.0]
    # round(2 + U[-1, 1]): 1 with p 1/4, 2 with p 1/2, 3 with p 1/4
    assert [within_binomial(int(c), N, q) for c, q in zip(counts, (0.25, 0.5, 0.25), strict=True)] == [True] * 3


def test_no_fault_delivers_everything_at_once() -> None:
    assert all(f.delivered and f.delay == 0 and not f.duplicated for f in fates(FaultRule(), n=1000))


@pytest.mark.parametrize("p", [0.1, 0.4])
def test_duplicates_come_at_their_rate(p: float) -> None:
    made = sum(f.duplicated for f in fates(FaultRule(duplicate=p)))
    assert within_binomial(made, N, p), (made, N * p)


def test_duplicates_are_counted_by_the_receiver() -> None:
    """What a duplicate does at the receiver: the copy is counted (Diag.duplicated); its
    content is the original's, so the agent's state does not change (it keeps the newest)."""
    schedule = schedule_for((FaultRule(duplicate=0.3),), 5, 0, 1, 0.05)
    stats = LinkStats()
    inbox = LinkInbox(schedule, stats)
    for k in range(2000):
        inbox.arrive(k, f"state {k}")
        fresh, current = inbox.view(k)
        assert fresh and current == f"state {k}"
    assert within_binomial(stats.duplicated, 2000, 0.3)


def test_reordered_messages_are_overtaken() -> None:
    rule = FaultRule(reorder=0.3)
    fs = fates(rule, integer_delays=True)
    reordered = [f for f in fs if f.reordered]
    assert within_binomial(len(reordered), N, 0.3)
    extra, counts = np.unique([f.delay for f in reordered], return_counts=True)
    assert extra.tolist() == [1.0, 2.0, 3.0]  # 1-3 extra ticks, evenly
    assert all(within_binomial(int(c), len(reordered), 1 / 3) for c in counts)
    assert all(f.delay == 0 for f in fs if not f.reordered)
    # at the receiver, a newer message overtakes a reordered one: it is never the current one
    schedule = schedule_for((rule,), 7, 0, 1, 0.05)
    inbox = LinkInbox(schedule, LinkStats())
    shown = set()
    for k in range(4000):
        inbox.arrive(k, k)
        fresh, current = inbox.view(k)
        if fresh:
            shown.add(current)
    overtaken = [t for t in range(3990) if fs[t].reordered and t not in shown]
    assert len(overtaken) > 0.5 * sum(f.reordered for f in fs[:3990])


def _runs(flags: list[bool], value: bool) -> list[int]:
    lengths, run = [], 0
    for flag in flags:
        if flag == value:
            run += 1
        elif run:
            lengths.append(run)
            run = 0
    return lengths


def test_gilbert_elliott_bursts_have_geometric_lengths() -> None:
    enter, leave = 0.05, 0.25
    fs = fates(FaultRule(burst_enter=enter, burst_exit=leave), n=100_000)
    bad = [f.burst for f in fs]
    assert all(not f.delivered for f in fs if f.burst)
    bursts, gaps = _runs(bad, True), _runs(bad, False)
    assert len(bursts) > 3000
    # run lengths are geometric: mean 1/leave in the bad state, 1/enter in the good one
    for lengths, p in ((bursts, leave), (gaps, enter)):
        mean, sd = float(np.mean(lengths)), math.sqrt(1 - p) / p / math.sqrt(len(lengths))
        assert abs(mean - 1 / p) < 5 * sd, (mean, 1 / p, sd)
    # P(length = 1) = p for a geometric law (a burst-free model, or bursts of one message, fail it)
    assert within_binomial(sum(n == 1 for n in bursts), len(bursts), leave)
    # the stationary loss is enter / (enter + leave)
    assert abs(np.mean(bad) - enter / (enter + leave)) < 0.02


def test_the_fate_of_a_message_depends_only_on_seed_link_and_tick() -> None:
    rule = FaultRule(drop=0.3, jitter=2.0, duplicate=0.2, reorder=0.1, burst_enter=0.05)
    a = schedule_for((rule,), 11, 2, 3, 0.05)
    b = schedule_for((rule,), 11, 2, 3, 0.05)
    assert [a.fate(t) for t in range(3000)] == [b.fate(t) for t in reversed(range(3000))][::-1]
    other = schedule_for((rule,), 11, 3, 2, 0.05)
    assert [a.fate(t) for t in range(500)] != [other.fate(t) for t in range(500)]
