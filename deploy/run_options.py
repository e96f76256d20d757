"""``formations run``'s options: the ones that change the scenario, as overrides of its fields,
and the checks that refuse a bad option before anything runs (exit 2, with the fix)."""

from __future__ import annotations

import argparse
import math
import re
from pathlib import Path

from deploy.scenario import Override, ScenarioError
from protocol.faults import FOREVER

ENDPOINT = re.compile(
    r"^(tcp|udp|tls|quic|ws)/(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9.-]+):(\d{1,5})$"
    r"|^unixsock-stream/.+$"
)


def cli_faults(args: argparse.Namespace) -> list[Override]:
    """The command line's link faults as one added [[fault]] table (none if it names none)."""
    if not (args.drop or args.latency or args.jitter or args.burst or args.duplicate or args.reorder):
        if args.fault_window:
            raise ScenarioError(
                "--fault-window: no link fault to apply in it: add --drop, --latency, "
                "--jitter, --burst, --duplicate or --reorder"
            )
        return []
    window = args.fault_window or (0.0, FOREVER)
    enter, leave = args.burst or (0.0, 1.0)
    table = {
        "from_s": window[0],
        "until_s": window[1],
        "drop": args.drop,
        "latency": args.latency,
        "jitter": args.jitter,
        "burst_enter": enter,
        "burst_exit": leave,
        "duplicate": args.duplicate,
        "reorder": args.reorder,
    }
    return [
        Override(
            "fault",
            table,
            "the link-fault options (--drop, --latency, --jitter, --burst, --duplicate, --reorder, --fault-window)",
        )
    ]


def cli_overrides(args: argparse.Namespace) -> list[Override]:
    """Every option of ``run`` that changes the scenario, as overrides of its fields."""
    out = []
    if args.seed is not None:
        out.append(Override("scenario.seed", args.seed, "--seed"))
    if args.duration is not None:
        out.append(Override("scenario.duration_s", args.duration, "--duration"))
    for name, value in args.set:
        field = "scenario.dt" if name == "dt" else f"params.{name}"
        out.append(Override(field, value, f"--set {name}"))
    if args.compensate:
        out.append(Override("params.compensate_latency", True, "--compensate"))
    return out + cli_faults(args)


def check_out(path: Path, option: str = "--out") -> None:
    """Refuse an output path that cannot take a recording, before anything runs."""
    try:
        if path.exists() and not path.is_file():
            raise ScenarioError(f"{option} {path}: not a regular file: give a new file name, e.g. runs/mine.mcap")
        path.parent.mkdir(parents=True, exist_ok=True)
        if path.exists():
            with open(path, "ab"):
                pass
        else:
            with open(path, "xb"):
                pass
            path.unlink()
    except OSError as error:
        raise ScenarioError(
            f"{option} {path}: cannot write there ({error.strerror or error}): give a writable file path"
        ) from None


def check_run_options(args: argparse.Namespace) -> None:
    if not (math.isfinite(args.speed) and 0 < args.speed <= 1000):
        raise ScenarioError(f"--speed: must be a number in (0, 1000] (sim seconds per wall second), got {args.speed}")
    if args.spare_robots < 0:
        raise ScenarioError(f"--spare-robots: a number of robot ids, 0 or more, got {args.spare_robots}")
    if args.live is not None and not 1 <= args.live <= 65535:
        raise ScenarioError(f"--live: a TCP port is 1-65535, got {args.live}")
    if args.netns is not None and not 0 <= args.netns <= 1:
        raise ScenarioError(f"--netns: the packet loss is a probability in [0, 1], got {args.netns}")
    for endpoint in args.connect:
        match = ENDPOINT.match(endpoint)
        if match is None or (match.group(3) and not 1 <= int(match.group(3)) <= 65535):
            raise ScenarioError(
                f"--connect {endpoint!r}: not a Zenoh endpoint: give PROTOCOL/HOST:PORT, e.g. tcp/127.0.0.1:7447"
            )
    if args.out is not None:
        check_out(args.out)
