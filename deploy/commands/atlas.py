"""``formations atlas``: families of generated cases run in parallel (deploy/atlas.py)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from deploy.commands import add_cluster_argument
from protocol.faults import FaultRule


def add_parser(sub: Any) -> None:
    at = sub.add_parser(
        "atlas",
        help="generate families of cases and run them in parallel",
        description="Families of generated cases (docs/atlas.md), run in-process "
        "in parallel; write atlas.csv, atlas.md, the failing cases as "
        "TOML and two pictures.",
    )
    at.add_argument(
        "--families",
        type=lambda t: t.split(","),
        metavar="F,...",
        default=["free", "switch", "turn", "stars", "obstacles"],
        help="free, switch, turn, stars, obstacles (default: all)",
    )
    at.add_argument("--cases", type=int, default=20, metavar="N", help="cases per family (default 20)")
    at.add_argument("--seed", type=int, default=1, help="the atlas seed (default 1)")
    at.add_argument("--box", type=float, default=4.0, metavar="M", help="side of the start box (default 4 m)")
    at.add_argument(
        "--density",
        type=float,
        default=0.03,
        metavar="F",
        help="obstacles: fraction of the area covered (default 0.03)",
    )
    at.add_argument(
        "--field",
        type=float,
        default=10.0,
        metavar="M",
        help="obstacles: how far the band of obstacles reaches beyond the start box (default 10 m)",
    )
    at.add_argument("--max-team", type=int, default=16, metavar="N", help="largest team (default 16)")
    at.add_argument("--compare", action="store_true", help="also run every case --paper-literal")
    at.add_argument("--jobs", type=int, metavar="N", help="parallel runs (default 2)")
    at.add_argument("--out", type=Path, metavar="DIR", help="default: runs/atlas-<time>")
    at.add_argument("--no-pictures", action="store_true", help="CSV and table only")
    at.add_argument("--quiet", action="store_true", help="no progress on stderr")
    add_cluster_argument(at)
    at.add_argument(
        "--table",
        type=Path,
        metavar="CSV",
        help="print the tables of an atlas.csv (e.g. of an interrupted atlas) and exit",
    )
    at.add_argument("--drop", type=float, default=0.0, metavar="P", help="link drop probability")
    at.add_argument("--latency", type=float, default=0.0, metavar="N", help="link latency (ticks)")
    at.add_argument("--compensate", action="store_true", help="followers extrapolate their leader's state over its age")
    at.set_defaults(handler=atlas_command)


def atlas_command(args: argparse.Namespace) -> int:
    from deploy import atlas

    faults = (FaultRule(drop=args.drop, latency=args.latency),) if (args.drop or args.latency) else ()
    return atlas.main(args, faults)
