"""How often an obstacle case's formation fits among its circles at all.

Usage: .venv/bin/python benchmarks/atlas_clearance.py [--cases 40] [--seed 1] [--field 10]

For each case of the ``obstacles`` family (deploy/atlas.py ``make_case``), robot 0 is
moved along a straight route at y = 0, heading along x, from its start to the band's
end, and the formation's places are laid from it: a position is clear when every place
is more than R + 0.05 m from every circle.  Prints, per case, the clear fraction of the
route and its longest clear stretch, then their mean and median.  Holding a formation
for 5 s at v_cruise takes 1 m of clear route.
"""

from __future__ import annotations

import argparse
import statistics

import numpy as np

from agents.formations import CATALOGUE
from deploy.atlas import RADIUS, _places, make_case
from deploy.scenario import parse_scenario

STEP_M, MARGIN_M = 0.05, 0.05


def clearance(index: int, seed: int, field: float) -> tuple[str, float, float]:
    """(case, clear fraction of the route, longest clear stretch in m)."""
    case = make_case("obstacles", index, seed, field=field)
    scenario = parse_scenario(case.text)
    circles = np.array(scenario.world.circles)
    relations = CATALOGUE[case.formation](case.team, case.d, RADIUS)
    x0 = scenario.robots[0].x
    clear: list[bool] = []
    for x in np.arange(x0, 2.0 + field, STEP_M):
        places = _places(relations, float(x), 0.0, 0.0)
        gaps = np.hypot(places[:, None, 0] - circles[None, :, 0], places[:, None, 1] - circles[None, :, 1])
        clear.append(bool((gaps - circles[None, :, 2]).min() > RADIUS + MARGIN_M))
    longest = run = 0
    for ok in clear:
        run = run + 1 if ok else 0
        longest = max(longest, run)
    return case.name, float(np.mean(clear)), longest * STEP_M


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=40)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--field", type=float, default=10.0, help="the band's length past the 4 m box (m)")
    args = parser.parse_args()
    rows = [clearance(i, args.seed, args.field) for i in range(args.cases)]
    print("case,clear_fraction,longest_clear_m")
    for name, fraction, longest in rows:
        print(f"{name},{fraction:.2f},{longest:.1f}")
    fractions = [r[1] for r in rows]
    longest_m = [r[2] for r in rows]
    print(
        f"# {len(rows)} cases, band {args.field:g} m: clear {statistics.mean(fractions):.0%} of the route on average "
        f"(median {statistics.median(fractions):.0%}); "
        f"longest clear stretch median {statistics.median(longest_m):.1f} m, "
        f"{sum(m < 1.0 for m in longest_m)} cases under 1 m"
    )


if __name__ == "__main__":
    main()
