"""Run chosen cases of an atlas by index, one at a time, and print one CSV row per case.

Usage: .venv/bin/python benchmarks/atlas_cases.py --family free --cases 1,9,42 [--seed 1]
       [--set c12_relayed_places=false ...]

A case is drawn from (atlas seed, family, index) alone (deploy/atlas.py ``make_case``), so
a row here is the same run as that case's corrected row of ``formations atlas`` with the
same seed; ``--set`` overrides parameters (a correction switched off).  The columns:
case, formation, team, d, deadline, converged, settling (s), final error (m), contacts,
smallest separation (m), CPU (s).
"""

from __future__ import annotations

import argparse
import math
import time

from deploy.atlas import FAMILIES, make_case
from deploy.runconfig import scenario_params
from deploy.runner import run_scenario
from deploy.scenario import parse_scenario


def _value(text: str) -> float | bool:
    if text.lower() in ("true", "false"):
        return text.lower() == "true"
    return float(text)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--family", choices=FAMILIES, default="free")
    parser.add_argument("--cases", required=True, help="indices, comma-separated")
    parser.add_argument("--seed", type=int, default=1, help="the atlas seed (default 1)")
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE")
    args = parser.parse_args()
    overrides = {name: _value(value) for name, value in (item.split("=", 1) for item in args.set)}
    print("case,formation,team,d,deadline_s,converged,settling_s,final_error_m,contacts,min_separation_m,cpu_s")
    for index in (int(i) for i in args.cases.split(",")):
        case = make_case(args.family, index, args.seed)
        scenario = parse_scenario(case.text)
        started = time.process_time()
        summary = run_scenario(scenario, scenario_params(scenario, False, overrides), record=False).summary
        phases = [p for p in summary["phases"] if p.get("counts", True)]
        settled = [p["settling_s"] for p in phases]
        settling = math.nan if any(s is None for s in settled) else max(settled)
        print(
            f"{case.name},{case.formation},{case.team},{case.d},{case.deadline_s:g},{summary['converged']},"
            f"{settling:.1f},{phases[-1]['final_error_m']:.3f},{summary['collisions']},"
            f"{summary['min_separation_m']:.3f},{time.process_time() - started:.1f}",
            flush=True,
        )


if __name__ == "__main__":
    main()
