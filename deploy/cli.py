"""The ``formations`` command line."""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
from collections.abc import Iterator, Sequence
from pathlib import Path

from agents.params import parameter_table
from deploy import api
from deploy.cluster import ClusterError
from deploy.ctl import add_ctl_parser, ctl_command
from deploy.deployment import Deployment, load_deployment
from deploy.keys_cli import add_keys_parser, keys_command
from deploy.netns import NetnsError
from deploy.pki import Authority, KeysError, load_authority
from deploy.run_options import check_run_options, cli_overrides
from deploy.runner import progress_printer
from deploy.scenario import DEFAULT_SCENARIO, Override, Scenario, ScenarioError, load_scenario, paper_scenarios
from deploy.summary import render_text
from deploy.supervisor import SupervisorError
from protocol.faults import FaultRule
from recording.layout import DEFAULT_ROBOTS, MAX_ROBOTS, layout_text
from recording.reader import RecordingError

EXIT_OK = 0
"""A complete run (or report) whose summary says what happened."""
EXIT_BAD_INPUT = 2
"""Bad input (a scenario, an option, a file): nothing ran."""
EXIT_INCOMPLETE = 3
"""The run failed or is incomplete (ticks missing, ended before its duration): see the summary."""
MAX_SWEEP_SEEDS = 1000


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


def _floats(text: str) -> list[float]:
    try:
        return [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected numbers separated by commas, got {text!r}") from None


def _sweep(args: argparse.Namespace) -> int:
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


def _pair(text: str) -> tuple[float, float]:
    try:
        a, b = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected two numbers A,B, got {text!r}") from None
    return a, b


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="formations",
        description="Decentralized robot formations from non-linear attractor dynamics "
        "(Monteiro & Bicho): run, record and measure teams of robots.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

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
        "--paper-literal", action="store_true", help="turn the corrections C1-C10 off: the equations exactly as written"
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
    run.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    run.add_argument("--quiet", action="store_true", help="no progress on stderr")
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

    rep = sub.add_parser(
        "report",
        help="the measures of a recorded run, from the MCAP alone",
        description="Recompute a run's measures from its recording (also a recording cut off by a crash).",
    )
    rep.add_argument("recording", type=Path, metavar="RUN.mcap")
    rep.add_argument("--json", action="store_true", help="one JSON object, as `run --json`")

    ren = sub.add_parser(
        "render",
        help="pictures of a recorded run in the paper's style",
        description="Snapshot panels (Fig. 6), heading-dynamics plots (Fig. 7) "
        "and the formation error over time, as PNG files.",
    )
    ren.add_argument("recording", type=Path, metavar="RUN.mcap")
    ren.add_argument("--out", type=Path, metavar="DIR", help="output folder (default: next to the file)")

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
    sw.add_argument(
        "--cluster",
        metavar="ADDRESS",
        help="run the points on the Dask scheduler at ADDRESS (tcp://host:8786), or on a local "
        "Dask cluster of N workers with local[:N] (docs/scale.md; default: local processes)",
    )
    sw.add_argument(
        "--mode",
        choices=["inprocess", "lockstep"],
        default="inprocess",
        help="inprocess (default) or lockstep: one OS process per robot over Zenoh",
    )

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
    at.add_argument("--max-team", type=int, default=16, metavar="N", help="largest team (default 16)")
    at.add_argument("--compare", action="store_true", help="also run every case --paper-literal")
    at.add_argument("--jobs", type=int, metavar="N", help="parallel runs (default 2)")
    at.add_argument("--out", type=Path, metavar="DIR", help="default: runs/atlas-<time>")
    at.add_argument("--no-pictures", action="store_true", help="CSV and table only")
    at.add_argument("--quiet", action="store_true", help="no progress on stderr")
    at.add_argument(
        "--cluster",
        metavar="ADDRESS",
        help="run the points on the Dask scheduler at ADDRESS (tcp://host:8786), or on a local "
        "Dask cluster of N workers with local[:N] (docs/scale.md; default: local processes)",
    )
    at.add_argument(
        "--table",
        type=Path,
        metavar="CSV",
        help="print the tables of an atlas.csv (e.g. of an interrupted atlas) and exit",
    )
    at.add_argument("--drop", type=float, default=0.0, metavar="P", help="link drop probability")
    at.add_argument("--latency", type=float, default=0.0, metavar="N", help="link latency (ticks)")
    at.add_argument("--compensate", action="store_true", help="followers extrapolate their leader's state over its age")

    for name, what in PROCESSES.items():
        sub.add_parser(name, help=what[1], add_help=False)

    add_keys_parser(sub)
    add_ctl_parser(sub)
    sub.add_parser("scenarios", help="list the scenarios in scenarios/")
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
    return parser


def _run(args: argparse.Namespace) -> int:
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


@contextlib.contextmanager
def _foreign_recording(path: Path, what: str) -> Iterator[None]:
    """A recording the reader opened but whose records are not this project's: a RecordingError."""
    try:
        yield
    except RecordingError:
        raise
    except (ValueError, IndexError, KeyError, TypeError) as error:
        raise RecordingError(
            f"{path}: cannot {what} this recording ({error!r}); give a recording made by `formations run`"
        ) from None


def _report(args: argparse.Namespace) -> int:
    with _foreign_recording(args.recording, "measure"):
        summary = api.open(args.recording).summary
    print(json.dumps(summary) if args.json else render_text(summary))
    return EXIT_OK if summary.get("complete") else EXIT_INCOMPLETE


def _render(args: argparse.Namespace) -> int:
    from recording.render import render

    out = args.out or args.recording.with_suffix("")
    with _foreign_recording(args.recording, "draw"):
        written = render(args.recording, out)
    for path in written:
        print(path)
    return 0


def _layout(out: Path, robots: int) -> int:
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


PROCESSES = {
    "world": ("world.process", "the world process (what the supervisor starts; see --help)"),
    "agent": ("agents.process", "one robot's process: formations agent --id N --run RUN ..."),
    "record": ("recording.process", "the recorder process: formations record --run RUN --out F"),
}


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in PROCESSES:  # the processes parse their own arguments
        import importlib

        module = importlib.import_module(PROCESSES[argv[0]][0])
        code: int = module.main(argv[1:])
        return code
    args = _parser().parse_args(argv)
    try:
        if args.command == "run":
            return _run(args)
        if args.command == "report":
            return _report(args)
        if args.command == "render":
            return _render(args)
        if args.command == "sweep":
            return _sweep(args)
        if args.command == "keys":
            return keys_command(args)
        if args.command == "ctl":
            return ctl_command(args)
        if args.command == "atlas":
            from deploy import atlas

            faults = (FaultRule(drop=args.drop, latency=args.latency),) if (args.drop or args.latency) else ()
            return atlas.main(args, faults)
        if args.command == "scenarios":
            for name in paper_scenarios():
                print(f"{name:24} {load_scenario(name).description}")
            return 0
        if args.command == "layout":
            return _layout(args.out, args.robots)
        if args.command == "params":
            if args.markdown:
                print("| name | symbol | unit | default | meaning |\n|---|---|---|---|---|")
            for name, symbol, unit, default, doc in parameter_table():
                if args.markdown:
                    print(f"| `{name}` | {symbol} | {unit} | {default} | {doc} |")
                else:
                    print(f"{name:28} {symbol:12} {unit:9} {default:>20}  {doc}")
            return 0
    except (ScenarioError, RecordingError, KeysError, ClusterError) as error:
        print(f"formations: {error}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except BrokenPipeError:  # e.g. `formations run --json | head`
        sys.stderr.close()
        return 0
    except (SupervisorError, NetnsError, OSError) as error:
        print(f"formations: the run failed: {error}", file=sys.stderr)
        return EXIT_INCOMPLETE
    except KeyboardInterrupt:
        print("\nformations: interrupted; the recording was finished and is readable", file=sys.stderr)
        return 130
    return 1


if __name__ == "__main__":
    sys.exit(main())
