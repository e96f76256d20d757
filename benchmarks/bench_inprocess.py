"""In-process lockstep throughput: ticks per second for the 4- and 6-robot paper scenarios.

Usage: python benchmarks/bench_inprocess.py [--repeats 3]
Prints the median over repeats of whole runs (world, agents, bus and codec;
the truth log is the only observer).  Target (issue 2): >= 2,000 ticks/s for 6 robots.
"""

from __future__ import annotations

import argparse
import statistics

from deploy.inprocess import run_inprocess
from deploy.runconfig import scenario_params
from deploy.scenario import load_scenario


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    print(f"{'scenario':24} {'robots':>6} {'ticks':>6} {'ticks/s (median)':>17} {'min':>8} {'max':>8}")
    for name in ("fig9-diamond-column", "fig11-star-a", "fig12-hexagon"):
        scenario = load_scenario(name)
        params = scenario_params(scenario)
        rates = []
        for _ in range(args.repeats):
            out = run_inprocess(scenario, params)
            rates.append(out.ticks / out.wall_s)
        print(
            f"{name:24} {len(scenario.robots):6d} {scenario.ticks:6d} "
            f"{statistics.median(rates):17,.0f} {min(rates):8,.0f} {max(rates):8,.0f}"
        )


if __name__ == "__main__":
    main()
