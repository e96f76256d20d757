"""Sweep points per minute: local worker processes against a local Dask cluster.

Usage: python benchmarks/bench_cluster_sweep.py [--scenario fig9-diamond-column] [--repeats 3]
       [--workers 2] [--lockstep]

Runs the same grid (latency 0, 2 x drop 0, 0.2 x seeds 1-2: 8 points) with
``formations sweep``'s executors in turn: ``--jobs N`` local processes, then
``--cluster local:N`` (the cluster's start-up is part of its time, as in a
command).  Prints points per minute as the median over repeats with the range,
and checks that both give the same CSV.  ``--lockstep`` also runs the grid in
lockstep mode (one OS process per robot) on the local Dask cluster.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from deploy.sweep import sweep

GRID = ([0.0, 2.0], [0.0, 0.2], 2, [False])


def timed_sweep(scenario: str, out: Path, workers: int, cluster: str | None, mode: str = "inprocess") -> float:
    """Points per minute of one sweep of GRID."""
    started = time.perf_counter()
    outcomes, _, _ = sweep(scenario, *GRID, out, jobs=workers, quiet=True, cluster=cluster, mode=mode)
    return len(outcomes) / (time.perf_counter() - started) * 60


def _rows(path: Path) -> list[str]:
    return path.read_text().replace(str(path.parent), "OUT").splitlines()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenario", default="fig9-diamond-column")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--lockstep", action="store_true")
    args = parser.parse_args()
    runs: dict[str, list[float]] = {"local processes": [], f"Dask local:{args.workers}": []}
    if args.lockstep:
        runs[f"Dask local:{args.workers}, lockstep"] = []
    with tempfile.TemporaryDirectory() as folder:
        for k in range(args.repeats):
            local, dask = Path(folder) / f"local-{k}", Path(folder) / f"dask-{k}"
            runs["local processes"].append(timed_sweep(args.scenario, local, args.workers, None))
            runs[f"Dask local:{args.workers}"].append(timed_sweep(args.scenario, dask, args.workers, "local"))
            if _rows(local / "sweep.csv") != _rows(dask / "sweep.csv"):
                raise SystemExit("the Dask cluster's sweep.csv differs from the local one")
            if args.lockstep:
                lockstep = Path(folder) / f"lockstep-{k}"
                key = f"Dask local:{args.workers}, lockstep"
                runs[key].append(timed_sweep(args.scenario, lockstep, args.workers, "local", "lockstep"))
    points = len(GRID[0]) * len(GRID[1]) * GRID[2]
    print(f"{args.scenario}: {points} points, {args.workers} workers, {args.repeats} repeats")
    print(f"{'executor':32} {'points/min (median)':>20} {'range':>16}")
    for name, rates in runs.items():
        print(f"{name:32} {statistics.median(rates):20.1f} {min(rates):7.1f}-{max(rates):<8.1f}")


if __name__ == "__main__":
    main()
