"""``formations sweep``: a grid of link-fault levels run, and its outcome plotted."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from deploy.commands import add_cluster_argument
from deploy.scenario import Override, ScenarioError, load_scenario

MAX_SWEEP_SEEDS = 1000


def add_parser(sub: Any) -> None:
    sw = sub.add_parser(
        "sweep",
        help="run a grid of link-fault levels and plot the outcome",
        description="Run SCENARIO in lockstep (deterministic: in-process, or one process per "
        "robot with --mode lockstep) for every latency x drop x seed (x compensation), in "
        "parallel on local processes or a Dask cluster (--cluster); write one MCAP per run, "
        "sweep.csv and PNG plots.",
    )
    sw.add_argument("scenario", help="a scenario name or file")
    sw.add_argument(
        "--latency", type=_floats, default=[0.0], metavar="L,...", help="link latencies in ticks (default 0)"
    )
    sw.add_argument("--drop", type=_floats, default=[0.0], metavar="P,...", help="drop probabilities (default 0)")
    sw.add_argument("--seeds", type=int, default=3, metavar="N", help="seeds 1..N (default 3)")
    sw.add_argument(
        "--compensate",
        choices=["off", "on", "both"],
        default="off",
        help="latency compensation in the followers (default off)",
    )
    sw.add_argument("--jobs", type=int, metavar="N", help="parallel runs (default: the cores)")
    sw.add_argument("--out", type=Path, metavar="DIR", help="default: runs/sweep-<scenario>-<time>")
    sw.add_argument("--quiet", action="store_true", help="no progress on stderr")
    add_cluster_argument(sw)
    sw.add_argument(
        "--mode",
        choices=["inprocess", "lockstep"],
        default="inprocess",
        help="inprocess (default) or lockstep: one OS process per robot over Zenoh",
    )
    sw.set_defaults(handler=sweep_command)


def _floats(text: str) -> list[float]:
    try:
        return [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected numbers separated by commas, got {text!r}") from None


def sweep_command(args: argparse.Namespace) -> int:
    from datetime import datetime

    from deploy.sweep import render_table, sweep

    if not 1 <= args.seeds <= MAX_SWEEP_SEEDS:
        raise ScenarioError(f"--seeds: the number of seeds (1..N) must be 1 to {MAX_SWEEP_SEEDS}, got {args.seeds}")
    if args.jobs is not None and not 1 <= args.jobs <= 256:
        raise ScenarioError(f"--jobs: must be 1 to 256, got {args.jobs}")
    if not args.latency or not args.drop:
        raise ScenarioError("--latency and --drop each need at least one value")
    name = load_scenario(args.scenario, [Override("scenario.seed", args.seeds, "--seeds")]).name
    for latency in args.latency:  # every grid point's faults, validated as a scenario's
        for drop in args.drop:
            load_scenario(
                args.scenario,
                [Override("fault", {"latency": latency, "drop": drop}, f"--latency {latency:g} --drop {drop:g}")],
            )
    if args.out is not None and args.out.exists() and not args.out.is_dir():
        raise ScenarioError(f"--out {args.out}: not a folder: give a folder for the sweep's files")
    if args.out is not None and args.out.is_dir() and any(args.out.glob("*.mcap")):
        raise ScenarioError(
            f"--out {args.out}: holds the recordings of another sweep (a run never "
            "overwrites one): give a new folder, or empty this one"
        )
    out = args.out or Path("runs") / f"sweep-{name}-{datetime.now().strftime('%Y%m%d-%H%M%S')}"
    compensation = {"off": [False], "on": [True], "both": [False, True]}[args.compensate]
    outcomes, csv_path, pngs = sweep(
        args.scenario,
        args.latency,
        args.drop,
        args.seeds,
        compensation,
        out,
        args.jobs,
        args.quiet,
        args.cluster,
        args.mode,
    )
    print(render_table(outcomes))
    print(f"{len(outcomes)} runs: {out}/ ({csv_path.name}, {', '.join(p.name for p in pngs)})")
    return 0
