"""What a run's spare robot ids cost (``formations run --spare-robots K``, default 2).

Usage: .venv/bin/python benchmarks/bench_spare_ids.py [--scenario NAME] [--duration S] [--repeats N]

Prints, in one run:
- the CPU time of making a run's identities (deploy/identities.py: one certificate and key per
  role, and the access-control policy) for the scenario's robots with 0 and with 2 spare ids,
  fastest of 25 (the only start-up work the spares add);
- the same lockstep run (default fig12-hexagon, 6 robots, 20 s sim, secure) with
  ``spare_robots=0`` and ``spare_robots=2``, alternated, ticks/s (the run's ticks over its wall
  time from the start to the world's end) and the whole call's wall time (start-up included),
  median over the repeats: the spares' access-control rules are in every session's policy.
Nothing is asserted on times; every recording goes to a temporary directory removed at the end.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import formations
from deploy.identities import RunIdentities
from protocol.keys import Keys


def _identities_cpu_s(robots: int) -> float:
    """The fastest of 25: CPU time to make the identities of ``robots`` robot ids and the rest."""
    best = float("inf")
    for _ in range(25):
        with tempfile.TemporaryDirectory() as directory:
            started = time.process_time()
            RunIdentities(Path(directory) / "keys", Keys("bench"), list(range(robots)))
            best = min(best, time.process_time() - started)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="fig12-hexagon")
    parser.add_argument("--duration", type=float, default=20.0)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    scenario = formations.load(args.scenario, duration_s=args.duration)
    team = len(scenario.robots)
    for spares in (0, 2):
        print(f"identities of {team} robots + {spares} spare ids: {_identities_cpu_s(team + spares) * 1e3:.2f} ms CPU")
    rates: dict[int, list[float]] = {0: [], 2: []}
    calls: dict[int, list[float]] = {0: [], 2: []}
    with tempfile.TemporaryDirectory() as directory:
        for k in range(args.repeats):
            for spares in (0, 2):
                started = time.perf_counter()
                result = formations.run(
                    scenario,
                    mode="lockstep",
                    out=Path(directory) / f"{spares}-{k}.mcap",
                    spare_robots=spares,
                    quiet=True,
                )
                calls[spares].append(time.perf_counter() - started)
                rates[spares].append(scenario.ticks / float(result.summary["wall_s"]))
    print(f"{args.scenario}, {team} robots, {scenario.ticks} ticks, lockstep, secure, median of {args.repeats}:")
    print("| spare ids | ticks/s (runs) | whole call, s (runs) |")
    print("|---|---|---|")
    for spares in (0, 2):
        runs = ", ".join(f"{r:.0f}" for r in rates[spares])
        whole = ", ".join(f"{c:.2f}" for c in calls[spares])
        print(
            f"| {spares} | {statistics.median(rates[spares]):.0f} ({runs}) | "
            f"{statistics.median(calls[spares]):.2f} ({whole}) |"
        )


if __name__ == "__main__":
    main()
