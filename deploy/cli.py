"""The ``formations`` command line."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from typing import Any

from agents.params import Params, parameter_table
from deploy.inprocess import run_inprocess
from deploy.runconfig import phase_specs, scenario_params
from deploy.scenario import DEFAULT_SCENARIO, ScenarioError, load_scenario, paper_scenarios
from deploy.summary import render_text, summarize


def _override(text: str) -> tuple[str, float | bool]:
    name, sep, value = text.partition("=")
    if not sep:
        raise argparse.ArgumentTypeError(f"--set expects NAME=VALUE, got {text!r}")
    lowered = value.strip().lower()
    if lowered in ("true", "false"):
        return name.strip(), lowered == "true"
    try:
        return name.strip(), float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--set {name}: {value!r} is not a number") from None


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="formations",
        description="Decentralized robot formations from non-linear attractor dynamics "
                    "(Monteiro & Bicho): run, record and measure teams of robots.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    run = sub.add_parser("run", help="run a scenario and print its measures",
                         description="Run a scenario (default: the Fig. 9 diamond) and print "
                                     "the measures of every phase.")
    run.add_argument("scenario", nargs="?", default=DEFAULT_SCENARIO,
                     help=f"a scenario name in scenarios/ or a TOML file (default {DEFAULT_SCENARIO})")
    run.add_argument("--mode", choices=["inprocess"], default="inprocess",
                     help="clock mode: inprocess = every node in one process, in lockstep")
    run.add_argument("--seed", type=int, help="override the scenario's seed")
    run.add_argument("--duration", type=float, metavar="S", help="override the run's length (s)")
    run.add_argument("--paper-literal", action="store_true",
                     help="turn the corrections C1-C6 off: the equations exactly as written")
    run.add_argument("--set", type=_override, action="append", default=[], metavar="NAME=VALUE",
                     help="override a parameter (see `formations params`); repeatable")
    run.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    run.add_argument("--quiet", action="store_true", help="no progress on stderr")

    sub.add_parser("scenarios", help="list the scenarios in scenarios/")
    params = sub.add_parser("params", help="print the parameter table (name, symbol, unit, default)")
    params.add_argument("--markdown", action="store_true", help="as a Markdown table (the README's)")
    return parser


def _run(args: argparse.Namespace) -> int:
    scenario = load_scenario(args.scenario)
    if args.seed is not None or args.duration is not None:
        from dataclasses import replace
        scenario = replace(scenario, seed=args.seed if args.seed is not None else scenario.seed,
                           duration_s=args.duration or scenario.duration_s)
    try:
        params = scenario_params(scenario, args.paper_literal, dict(args.set))
    except KeyError as error:
        known = ", ".join(Params().as_dict())
        raise ScenarioError(f"--set: unknown parameter {error.args[0]!r} (known: {known})") from None

    def progress(tick: int, total: int) -> None:
        if not args.quiet:
            print(f"\r  t = {tick * scenario.dt:7.1f} / {scenario.duration_s:.0f} s",
                  end="", file=sys.stderr, flush=True)

    output = run_inprocess(scenario, params, progress=progress)
    if not args.quiet:
        print("\r" + " " * 40 + "\r", end="", file=sys.stderr)
    summary: dict[str, Any] = summarize(
        output.truth, phase_specs(scenario), [r.radius for r in scenario.robots], scenario.dt,
        scenario=scenario.name, mode=args.mode, seed=scenario.seed,
        paper_literal=args.paper_literal, wall_s=round(output.wall_s, 4))
    print(json.dumps(summary) if args.json else render_text(summary))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        if args.command == "run":
            return _run(args)
        if args.command == "scenarios":
            for name in paper_scenarios():
                print(f"{name:24} {load_scenario(name).description}")
            return 0
        if args.command == "params":
            if args.markdown:
                print("| name | symbol | unit | default | meaning |\n|---|---|---|---|---|")
            for name, symbol, unit, default, doc in parameter_table():
                if args.markdown:
                    print(f"| `{name}` | {symbol} | {unit} | {default} | {doc} |")
                else:
                    print(f"{name:28} {symbol:12} {unit:9} {default:>20}  {doc}")
            return 0
    except ScenarioError as error:
        print(f"formations: {error}", file=sys.stderr)
        return 2
    return 1


if __name__ == "__main__":
    sys.exit(main())
