"""``formations scenarios``, ``layout`` and ``params``: what ships with the package, printed
or written out."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from agents.params import parameter_table
from deploy.scenario import ScenarioError, load_scenario, paper_scenarios
from recording.layout import DEFAULT_ROBOTS, MAX_ROBOTS, layout_text


def add_parsers(sub: Any) -> None:
    sub.add_parser("scenarios", help="list the scenarios in scenarios/").set_defaults(handler=scenarios_command)
    layout = sub.add_parser("layout", help="write the Foxglove layout (import it in Foxglove's Layout menu)")
    layout.add_argument(
        "--out",
        type=Path,
        default=Path("formations-layout.json"),
        metavar="FILE",
        help="where to write it (default formations-layout.json; - for stdout)",
    )
    layout.add_argument(
        "--robots",
        type=int,
        default=DEFAULT_ROBOTS,
        metavar="N",
        help=f"one series per robot 0..N-1 in each plot (default {DEFAULT_ROBOTS}; 1..{MAX_ROBOTS})",
    )
    params = sub.add_parser("params", help="print the parameter table (name, symbol, unit, default)")
    params.add_argument("--markdown", action="store_true", help="as a Markdown table (docs/parameters.md's)")
    layout.set_defaults(handler=layout_command)
    params.set_defaults(handler=params_command)


def scenarios_command(args: argparse.Namespace) -> int:
    for name in paper_scenarios():
        print(f"{name:24} {load_scenario(name).description}")
    return 0


def layout_command(args: argparse.Namespace) -> int:
    out, robots = args.out, args.robots
    if not 1 <= robots <= MAX_ROBOTS:
        raise ScenarioError(f"--robots {robots}: a team has 1 to {MAX_ROBOTS} robots; give the scenario's team size")
    text = layout_text(robots)
    if str(out) == "-":
        print(text, end="")
        return 0
    try:
        out.write_text(text)
    except OSError as error:
        raise ScenarioError(
            f"--out {out}: cannot write the layout ({error.strerror}); choose a writable path"
        ) from None
    print(out)
    return 0


def params_command(args: argparse.Namespace) -> int:
    if args.markdown:
        print("| name | symbol | unit | default | meaning |\n|---|---|---|---|---|")
    for name, symbol, unit, default, doc in parameter_table():
        if args.markdown:
            print(f"| `{name}` | {symbol} | {unit} | {default} | {doc} |")
        else:
            print(f"{name:28} {symbol:12} {unit:9} {default:>20}  {doc}")
    return 0
