"""benchmarks/bench_decentralization.py in a reduced form (N up to 16): its table and its flatness figures."""

from __future__ import annotations

import importlib.util
import re
import sys
from pathlib import Path
from types import ModuleType

import pytest

PATH = Path(__file__).parents[2] / "benchmarks" / "bench_decentralization.py"


def _module() -> ModuleType:
    spec = importlib.util.spec_from_file_location("bench_decentralization", PATH)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def bench() -> ModuleType:
    return _module()


@pytest.fixture(scope="module")
def rows(bench: ModuleType) -> list:  # type: ignore[type-arg]
    return bench.measure_agents(16, ticks=120, repeats=3)


def test_an_agent_receives_and_sends_the_same_whatever_the_team(rows: list) -> None:  # type: ignore[type-arg]
    """Robot 1: its sense and its leader's state in, its state and its cmd out, 3 subscriptions,
    the same bytes for every N and obstacle count (counted, not timed)."""
    assert {r.n for r in rows} == {2, 4, 8, 16}
    assert {r.obstacles for r in rows} == {0, 50, 500}
    for r in rows:
        assert (r.received, r.sent, r.subscriptions) == (2.0, 2.0, 3), r
    assert len({(r.bytes_in, r.bytes_out) for r in rows}) == 1
    assert all(r.bytes_in > 200 for r in rows)


def test_the_obstacles_reach_the_agent(rows: list) -> None:  # type: ignore[type-arg]
    """With 500 circles robot 1 senses more than its leader: the obstacle figures measure work."""
    by = {(r.n, r.obstacles): r.returns for r in rows}
    assert all(by[n, 500] > by[n, 0] + 1 for n in (2, 4, 8, 16))


def test_the_agent_work_does_not_grow_with_the_team(bench: ModuleType, rows: list) -> None:  # type: ignore[type-arg]
    """The flatness, counted rather than timed (the timed figures are the benchmark's, and on a
    shared machine they jump by 1.5x from one run to the next): from N = 4 (robot 1 has a
    follower from N = 3) to N = 16 at every obstacle count, and from N = 2 without obstacles,
    robot 1's calls per tick stay within 1.2x; the obstacles add calls, so the count measures
    the work."""
    assert set(bench.team_flatness(rows, 4)) == {0, 50, 500}
    calls = {(n, k): bench.calls_per_tick(n, k, ticks=120) for n in (2, 4, 16) for k in (0, 50, 500)}
    for k in (0, 50, 500):
        assert calls[16, k] <= bench.LIMIT * calls[4, k], calls
    assert calls[16, 0] <= bench.LIMIT * calls[2, 0], calls
    assert calls[4, 500] > calls[4, 0], calls


def test_the_table_prints_the_claim_ratio_and_its_verdict(bench: ModuleType, rows: list) -> None:  # type: ignore[type-arg]
    world = bench.measure_world(16, repeats=1)
    assert [(n, k) for n, k, _ in world] == [(2, 0), (2, 50), (2, 500), (16, 0), (16, 50), (16, 500)]
    assert all(f.median > 0 for _, _, f in world)
    text = bench.render(rows, world)
    ratio, n, obstacles = bench.flatness(rows)
    assert (n, obstacles) == (16, 500)
    printed = re.search(r"at N = 16 with 500 obstacles / at N = 2 with none = [\d.]+ / [\d.]+ us = ([\d.]+)", text)
    assert printed is not None and float(printed.group(1)) == pytest.approx(ratio, abs=1e-3)
    assert ("the claim (within 1.2x) holds" in text) == (ratio <= 1.2)
    assert ("does NOT hold" in text) == (ratio > 1.2)


def test_the_plot_is_written(bench: ModuleType, rows: list, tmp_path: Path) -> None:  # type: ignore[type-arg]
    path = bench.plot(rows, bench.measure_world(16, repeats=1), tmp_path / "d.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
