"""A script stepping a lockstep run tick by tick against the same run free-running (ticks/s).

Usage: .venv/bin/python benchmarks/bench_api.py [--scenario NAME] [--duration S] [--repeats N]

Prints, in one run, for one scenario (default fig12-hexagon, 6 robots, 20 s sim):
- free-running: ``formations.run(mode="lockstep")``, the world holding only where the
  scenario has process faults (none here);
- driven, one step at a time: ``formations.start`` and ``run.step(1)`` until the end (the
  world holds before every tick and waits for the script's go);
- driven, in strides of 50 ticks (``run.step(50)``): the world still holds at every tick.
Ticks/s is the run's ticks over the wall time from the start to the world's end (the
processes' start-up excluded), median over the repeats; nothing is asserted on times.
Every recording goes to a temporary directory removed at the end.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import formations


def _free(scenario: formations.Scenario, out: Path) -> float:
    result = formations.run(scenario, mode="lockstep", out=out)
    return scenario.ticks / float(result.summary["wall_s"])


def _driven(scenario: formations.Scenario, out: Path, stride: int) -> float:
    with formations.start(scenario, mode="lockstep", out=out) as run:
        run.step(0)
        started = time.perf_counter()
        while run.tick < scenario.ticks:
            run.step(stride)
        wall_s = time.perf_counter() - started
    return scenario.ticks / wall_s


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="fig12-hexagon")
    parser.add_argument("--duration", type=float, default=20.0, metavar="S")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    scenario = formations.load(args.scenario, duration_s=args.duration)
    cases: dict[str, Callable[[Path], float]] = {
        "free-running lockstep": lambda out: _free(scenario, out),
        "driven, step(1) each tick": lambda out: _driven(scenario, out, 1),
        "driven, step(50)": lambda out: _driven(scenario, out, 50),
    }
    print(f"{scenario.name}: {len(scenario.robots)} robots, {scenario.ticks} ticks, median of {args.repeats}")
    with tempfile.TemporaryDirectory(prefix="bench-api-") as tmp:
        rates: dict[str, float] = {}
        for name, case in cases.items():
            values = [case(Path(tmp) / f"case{len(rates)}-{k}.mcap") for k in range(args.repeats)]
            rates[name] = statistics.median(values)
            print(f"  {name:28} {rates[name]:8.0f} ticks/s   ({', '.join(f'{v:.0f}' for v in values)})")
    free = rates["free-running lockstep"]
    for name in list(cases)[1:]:
        print(f"  {name:28} {100 * rates[name] / free:7.1f} % of free-running")


if __name__ == "__main__":
    main()
