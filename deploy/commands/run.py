"""``formations run``: a scenario run in one of the clock modes, recorded and measured."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from deploy import api
from deploy.commands import EXIT_INCOMPLETE, EXIT_OK
from deploy.deployment import Deployment, load_deployment
from deploy.pki import Authority, KeysError, load_authority
from deploy.run_options import check_run_options, cli_overrides
from deploy.runner import progress_printer
from deploy.scenario import DEFAULT_SCENARIO, Scenario, ScenarioError, load_scenario
from deploy.summary import render_text


def add_parser(sub: Any) -> None:
    run = sub.add_parser(
        "run",
        help="run a scenario and print its measures",
        description="Run a scenario (default: the Fig. 9 diamond) and print the measures of every phase.",
    )
    run.add_argument(
        "scenario",
        nargs="?",
        default=DEFAULT_SCENARIO,
        help=f"a scenario name in scenarios/ or a TOML file (default {DEFAULT_SCENARIO})",
    )
    run.add_argument(
        "--mode",
        choices=["lockstep", "realtime", "inprocess"],
        default="lockstep",
        help="lockstep (default): one OS process per robot over Zenoh, the world "
        "waits for every agent; realtime: the same on the wall clock; "
        "inprocess: every node in one process, the deterministic reference",
    )
    run.add_argument(
        "--speed", type=float, default=1.0, metavar="X", help="realtime: sim seconds per wall second (default 1)"
    )
    run.add_argument(
        "--topology",
        choices=["auto", "router", "peer"],
        default="auto",
        help="router: every process a client of one router; peer: a configured mesh "
        "(each pair linked directly); auto (default): peer up to 16 robots without "
        "process faults, else router (the mesh is faster for small teams, the "
        "router scales and re-links a frozen or restarted agent)",
    )
    run.add_argument(
        "--netns",
        type=float,
        nargs="?",
        const=0.0,
        metavar="LOSS",
        help="every process in its own network namespace (root; iproute2, nftables), "
        "optionally with this packet loss on every link, e.g. --netns 0.1",
    )
    run.add_argument(
        "--connect",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="use the Zenoh router at ENDPOINT instead of starting one (needs --insecure)",
    )
    run.add_argument(
        "--insecure",
        action="store_true",
        help="for comparison only: no certificates, no TLS, no access control; anyone "
        "who reaches the router can join and forge any message (docs/security.md)",
    )
    run.add_argument(
        "--deploy",
        type=Path,
        metavar="FILE",
        help="run over several hosts as the deployment file says (docs/deployment.md)",
    )
    run.add_argument(
        "--ca",
        type=Path,
        metavar="DIR",
        help="sign the run's certificates with the CA of `formations keys init DIR` (default: a CA made for the run)",
    )
    run.add_argument(
        "--agent-arg", action="append", default=[], metavar="ARG", help="pass ARG to every agent process (repeatable)"
    )
    run.add_argument(
        "--world-arg", action="append", default=[], metavar="ARG", help="pass ARG to the world process (repeatable)"
    )
    run.add_argument("--seed", type=int, help="override the scenario's seed")
    run.add_argument("--duration", type=float, metavar="S", help="override the run's length (s)")
    run.add_argument(
        "--paper-literal", action="store_true", help="turn the corrections C1-C18 off: the equations exactly as written"
    )
    run.add_argument(
        "--set",
        type=_override,
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="override a parameter (see `formations params`); repeatable",
    )
    run.add_argument(
        "--out", type=Path, metavar="RUN.mcap", help="where to record (default: runs/<scenario>-<time>.mcap)"
    )
    run.add_argument("--no-record", action="store_true", help="--mode inprocess: measure only, write no MCAP")
    run.add_argument(
        "--live",
        nargs="?",
        type=int,
        const=8765,
        metavar="PORT",
        help="serve the Foxglove channels live while the run goes: ws://127.0.0.1:PORT "
        "(default 8765) for Foxglove, PORT+1 for Lichtblick (foxglove.websocket.v1); "
        "best with --mode realtime",
    )
    run.add_argument(
        "--spare-robots",
        type=int,
        default=2,
        metavar="K",
        help="lockstep, realtime: K robot ids for `formations ctl RUN add` (their certificates "
        "and access control are made at the start; default 2)",
    )
    run.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    run.add_argument(
        "--quiet", action="store_true", help="no progress and no info lines on stderr, only warnings and errors"
    )
    faults = run.add_argument_group(
        "link faults",
        "on every robot-to-robot link, added to the scenario's [[fault]] tables; "
        "latency and jitter are in ticks (lockstep, inprocess) or milliseconds (realtime)",
    )
    faults.add_argument("--drop", type=float, default=0.0, metavar="P", help="drop probability")
    faults.add_argument("--latency", type=float, default=0.0, metavar="N", help="delay")
    faults.add_argument("--jitter", type=float, default=0.0, metavar="N", help="uniform +- jitter")
    faults.add_argument(
        "--burst",
        type=_pair,
        metavar="ENTER,EXIT",
        help="Gilbert-Elliott burst loss: P(good->bad), P(bad->good) per message",
    )
    faults.add_argument("--duplicate", type=float, default=0.0, metavar="P")
    faults.add_argument("--reorder", type=float, default=0.0, metavar="P")
    faults.add_argument(
        "--fault-window", type=_pair, metavar="FROM,UNTIL", help="apply these faults only from FROM to UNTIL s"
    )
    faults.add_argument(
        "--compensate", action="store_true", help="followers extrapolate their leader's state over its age"
    )
    run.set_defaults(handler=run_command)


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


def _pair(text: str) -> tuple[float, float]:
    try:
        a, b = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected two numbers A,B, got {text!r}") from None
    return a, b


def run_command(args: argparse.Namespace) -> int:
    if args.no_record and args.mode != "inprocess":
        raise ScenarioError(
            "--no-record works with --mode inprocess only: a distributed run is "
            "measured from its recording (drop --no-record, or add --mode inprocess)"
        )
    check_run_options(args)
    scenario = load_scenario(args.scenario, cli_overrides(args))  # one validation, overrides in
    try:
        result = api.run(
            scenario,
            mode=args.mode,
            out=args.out,
            record=not args.no_record,
            paper_literal=args.paper_literal,
            live_port=args.live,
            progress=progress_printer(scenario, args.quiet),
            connect=args.connect,
            extra_args={
                "agent": args.agent_arg,
                "recorder": [] if args.live is None else ["--live", str(args.live)],
                "world": [*args.world_arg, "--speed", str(args.speed)],
            },
            topology=args.topology,
            netns_loss=args.netns,
            secure=not args.insecure,
            authority=_authority(args),
            deployment=_deployment(args, scenario),
            quiet=args.quiet,
            spare_robots=args.spare_robots,
        )
    finally:
        if not args.quiet and sys.stderr.isatty():
            print("\r" + " " * 60 + "\r", end="", file=sys.stderr)
    summary = result.summary
    print(json.dumps(summary) if args.json else render_text(summary))
    return EXIT_OK if summary.get("complete") else EXIT_INCOMPLETE


def _authority(args: argparse.Namespace) -> Authority | None:
    """The CA of ``--ca``; with ``--insecure``, a warning that says what the run gives up."""
    if args.insecure:
        if args.ca is not None:
            raise ScenarioError("--ca and --insecure contradict each other: drop one")
        print(
            "formations: --insecure: for comparison only; no authentication, no encryption, "
            "no access control: anyone who reaches the router can join the run and forge any "
            "message",
            file=sys.stderr,
        )
        return None
    if args.connect:
        raise ScenarioError(
            "--connect: a secure run starts its own router; add --insecure to use "
            "an existing router without authentication"
        )
    if args.ca is None:
        return None
    try:
        return load_authority(args.ca)
    except KeysError as error:
        raise ScenarioError(f"--ca: {error}") from None


def _deployment(args: argparse.Namespace, scenario: Scenario) -> Deployment | None:
    if args.deploy is None:
        return None
    if args.mode == "inprocess" or args.insecure or args.connect or args.netns is not None:
        raise ScenarioError(
            "--deploy: a deployed run is distributed and secure, with its own routers: "
            "drop --mode inprocess, --insecure, --connect and --netns"
        )
    return load_deployment(args.deploy, [r.id for r in scenario.robots])
