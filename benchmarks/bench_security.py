"""What security costs: secure runs (mutual TLS + access control) against ``--insecure``.

Usage: .venv/bin/python benchmarks/bench_security.py [--repeats N] [--rounds N]

Prints, in one run:
1. lockstep ticks/s for 6 robots (fig12-hexagon, 40 s sim) and 16 robots
   (tests/cases/column-16.toml, 20 s sim), topology auto (a peer mesh for both),
   secure and insecure runs interleaved, medians of the repeats, and the cost in %;
2. a Zenoh ping-pong round trip (64 bytes, the pong in a subprocess) over TCP,
   TLS (mutual) and TLS with an access-control policy, client -> router ->
   client and peer <-> peer;
3. (root) lockstep ticks/s of fig9 (40 s sim) over three hosts in network namespaces
   (deploy/examples/three-hosts-netns.toml, a router per host) against one host
   (topology router), both secure;
4. realtime, 20 Hz, secure: the largest column that holds 20 Hz
   (benchmarks/bench_distributed.py's ladder and criteria).

The machine is shared, so nothing is asserted on times.  Every recording goes to a
temporary directory removed at the end; every process started here is stopped by PID.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import zenoh

from deploy.deployment import load_deployment
from deploy.pki import Authority, issue, new_authority, write_identity, write_private
from deploy.runconfig import scenario_params
from deploy.scenario import Scenario, load_scenario
from deploy.supervisor import run_distributed
from protocol.transport import ACCESS_CONTROL, free_tcp_endpoint, zenoh_config

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_distributed import print_realtime, realtime_ladder, stop_pong, wait_ready  # noqa: E402

PONG = """
import sys, threading
from pathlib import Path
import zenoh
from protocol.transport import zenoh_config
kind, endpoint, identity = sys.argv[1], sys.argv[2], sys.argv[3]
keys = Path(identity) if identity else None
mode = "client" if kind == "router" else "peer"
listen = [endpoint] if kind == "peer" else None
connect = [endpoint] if kind == "router" else None
session = zenoh.open(zenoh_config(mode, connect=connect, listen=listen, identity=keys, gossip=False))
publisher = session.declare_publisher("bench/pong", congestion_control=zenoh.CongestionControl.BLOCK)
subscriber = session.declare_subscriber("bench/ping", lambda s: publisher.put(s.payload.to_bytes()))
print("ready", flush=True)
sys.stdin.read()
subscriber.undeclare(); publisher.undeclare(); session.close()
"""


def say(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


# --- 1. lockstep ---------------------------------------------------------------------------


def cpu_s() -> float:
    """CPU seconds of this process (the supervisor and its router) and of its reaped children
    (every process of the runs it supervised)."""
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def ticks_per_s(scenario: Scenario, secure: bool, out: Path) -> tuple[float, float]:
    """(ticks per wall second, CPU milliseconds per tick over every process of the run)."""
    before = cpu_s()
    result = run_distributed(
        scenario, scenario_params(scenario), mode="lockstep", out=out, secure=secure, announce=lambda text: None
    )
    cpu = cpu_s() - before
    with contextlib.suppress(OSError):
        out.unlink()
    ticks = float(result.summary["ticks"])
    return ticks / float(result.summary["wall_s"]), 1000.0 * cpu / ticks


Samples = list[tuple[float, float]]


def lockstep(repeats: int, tmp: Path) -> list[tuple[str, Samples, Samples]]:
    cases = [
        ("6 robots (fig12-hexagon, 40 s sim)", replace(load_scenario("fig12-hexagon"), duration_s=40.0)),
        (
            "16 robots (column-16, 20 s sim)",
            replace(load_scenario(str(ROOT / "tests" / "cases" / "column-16.toml")), duration_s=20.0),
        ),
    ]
    table = []
    for title, scenario in cases:
        secure: Samples = []
        insecure: Samples = []
        for k in range(repeats):  # interleaved: a busy spell on the machine hits both
            for flag, into in (
                ((True, secure), (False, insecure)) if k % 2 == 0 else ((False, insecure), (True, secure))
            ):
                rate, cpu = ticks_per_s(scenario, flag, tmp / "run.mcap")
                into.append((rate, cpu))
                say(
                    f"  {title}: {'secure' if flag else 'insecure'} {rate:.0f} ticks/s, "
                    f"{cpu:.2f} CPU ms/tick, load {os.getloadavg()[0]:.1f}"
                )
        table.append((title, secure, insecure))
    return table


def print_lockstep(table: list[tuple[str, Samples, Samples]], repeats: int) -> None:
    print(f"=== 1. lockstep, topology auto, median of {repeats} (interleaved) ===")
    print(
        "ticks/s: wall clock, at the machine's load; CPU ms/tick: every process of the run "
        "(supervisor and router, world, recorder, agents), which the load does not inflate"
    )
    print(
        f"{'team':36} {'ticks/s TLS+ACL':>15} {'insecure':>9} {'cost':>6}   {'CPU ms/tick TLS+ACL':>19} "
        f"{'insecure':>9} {'cost':>6}"
    )
    for title, secure, insecure in table:
        rs, ri = (statistics.median(r for r, _ in x) for x in (secure, insecure))
        cs, ci = (statistics.median(c for _, c in x) for x in (secure, insecure))
        print(
            f"{title:36} {rs:15.0f} {ri:9.0f} {100 * (ri - rs) / ri:5.1f}%   {cs:19.2f} {ci:9.2f} "
            f"{100 * (cs - ci) / ci:5.1f}%"
        )
        for label, runs in (("TLS+ACL", secure), ("insecure", insecure)):
            print(f"    {label:9} " + "  ".join(f"{r:.0f}/s {c:.2f}ms" for r, c in runs))
    sys.stdout.flush()


# --- 2. ping-pong ----------------------------------------------------------------------------


def identity(tmp: Path, authority: Authority, role: str, policy: dict[str, Any]) -> Path:
    cert, key = issue(authority, role)
    path = write_identity(tmp / role, authority.cert_pem, cert, key)
    write_private(path / ACCESS_CONTROL, json.dumps(policy).encode())
    return path


def bench_policy(roles: list[str]) -> dict[str, Any]:
    """Default deny; each role may say and hear bench/** (rules shaped like the run's)."""
    every = ["put", "declare_subscriber", "query", "reply", "declare_queryable"]
    rules = [
        {
            "id": f"{flow}",
            "messages": every,
            "flows": [flow],
            "permission": "allow",
            "key_exprs": ["bench/ping", "bench/pong"],
        }
        for flow in ("ingress", "egress")
    ]
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": [{"id": "members", "cert_common_names": roles}],
        "policies": [{"id": "p", "rules": ["ingress", "egress"], "subjects": ["members"]}],
    }


def round_trips(session: zenoh.Session, rounds: int, warmup: int = 200) -> list[float]:
    """``rounds`` round trips in microseconds, 64-byte payload, one at a time."""
    answered = threading.Condition()
    last = [-1]

    def on_pong(sample: zenoh.Sample) -> None:
        with answered:
            last[0] = int.from_bytes(sample.payload.to_bytes()[:8], "little")
            answered.notify()

    subscriber = session.declare_subscriber("bench/pong", on_pong)
    publisher = session.declare_publisher("bench/ping", congestion_control=zenoh.CongestionControl.BLOCK)
    seq = 0

    def once(timeout_s: float) -> float | None:
        nonlocal seq
        seq += 1
        with answered:
            sent = time.perf_counter_ns()
            publisher.put(seq.to_bytes(8, "little") + bytes(56))
            if not answered.wait_for(lambda: last[0] == seq, timeout=timeout_s):
                return None
            return (time.perf_counter_ns() - sent) / 1000.0

    try:
        deadline = time.monotonic() + 15.0
        while once(0.2) is None:
            if time.monotonic() > deadline:
                raise RuntimeError("no pong within 15 s")
        samples = []
        for k in range(warmup + rounds):
            rtt = once(5.0)
            if rtt is None:
                raise RuntimeError("a pong was lost")
            if k >= warmup:
                samples.append(rtt)
        return samples
    finally:
        subscriber.undeclare()  # type: ignore[no-untyped-call]
        publisher.undeclare()  # type: ignore[no-untyped-call]


def ping_pong(rounds: int, tmp: Path) -> list[tuple[str, float, float]]:
    authority = new_authority()
    roles = ["router", "ping", "pong"]
    ids = {
        "tls": {r: identity(tmp / "tls", authority, r, {"enabled": False}) for r in roles},
        "tls + ACL": {r: identity(tmp / "acl", authority, r, bench_policy(roles)) for r in roles},
    }
    table = []
    for kind, path in (("router", "client -> router -> client"), ("peer", "peer <-> peer")):
        for link in ("tcp", "tls", "tls + ACL"):
            label = f"{path}, {link}"
            say(f"  ping-pong: {label}")
            own = ids.get(link, {})
            endpoint = free_tcp_endpoint(protocol="tcp" if link == "tcp" else "tls")
            opened: list[zenoh.Session] = []
            pong: subprocess.Popen[bytes] | None = None
            try:
                if kind == "router":
                    opened.append(zenoh.open(zenoh_config("router", listen=[endpoint], identity=own.get("router"))))
                pong = subprocess.Popen(
                    [sys.executable, "-c", PONG, kind, endpoint, str(own.get("pong", ""))],
                    stdin=subprocess.PIPE,
                    stdout=subprocess.PIPE,
                    cwd=ROOT,
                )
                wait_ready(pong)
                ping = zenoh.open(
                    zenoh_config(
                        "client" if kind == "router" else "peer",
                        connect=[endpoint],
                        identity=own.get("ping"),
                        gossip=False,
                    )
                )
                opened.append(ping)
                samples = sorted(round_trips(ping, rounds))
                table.append((label, statistics.median(samples), samples[int(0.99 * len(samples))]))
            finally:
                if pong is not None:
                    stop_pong(pong)
                for session in reversed(opened):
                    session.close()  # type: ignore[no-untyped-call]
    return table


def print_ping_pong(table: list[tuple[str, float, float]], rounds: int) -> None:
    print(f"\n=== 2. Zenoh ping-pong, 64-byte payload, {rounds} round trips after 200 warm-up ===")
    print(f"{'path':44} {'median':>9} {'p99':>9}")
    for label, median, p99 in table:
        print(f"{label:44} {median:7.0f} us {p99:7.0f} us")


# --- 3. three hosts ---------------------------------------------------------------------------


def three_hosts(repeats: int, tmp: Path) -> tuple[list[float], list[float]]:
    scenario = replace(load_scenario("fig9-diamond-column"), duration_s=40.0)
    deployment = load_deployment(
        ROOT / "deploy" / "examples" / "three-hosts-netns.toml", [r.id for r in scenario.robots]
    )
    hosts: list[float] = []
    one: list[float] = []
    for _ in range(repeats):
        for into, kwargs in ((hosts, {"deployment": deployment}), (one, {"topology": "router"})):
            (tmp / "h.mcap").unlink(missing_ok=True)  # recordings are created exclusively
            result = run_distributed(
                scenario,
                scenario_params(scenario),
                mode="lockstep",
                out=tmp / "h.mcap",
                announce=lambda text: None,
                **kwargs,
            )
            into.append(float(result.summary["ticks"]) / float(result.summary["wall_s"]))
            say(f"  fig9 {'3 hosts' if into is hosts else '1 host'}: {into[-1]:.0f} ticks/s")
    return hosts, one


def print_three_hosts(hosts: list[float], one: list[float]) -> None:
    print(f"\n=== 3. fig9 lockstep (40 s sim), secure, topology router, median of {len(hosts)} ===")
    print(
        f"three hosts (netns, a router each): {statistics.median(hosts):.0f} ticks/s  "
        f"[{' '.join(f'{v:.0f}' for v in hosts)}]"
    )
    print(
        f"one host (loopback, one router):    {statistics.median(one):.0f} ticks/s  "
        f"[{' '.join(f'{v:.0f}' for v in one)}]"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=3, help="lockstep runs of each kind (default 3)")
    parser.add_argument("--rounds", type=int, default=3000, help="ping-pong round trips (default 3000)")
    parser.add_argument(
        "--sizes",
        type=lambda text: [int(n) for n in text.split(",")],
        default=[32, 48, 64, 80],
        metavar="N,N,...",
        help="the realtime ladder's team sizes (default 32,48,64,80)",
    )
    parser.add_argument(
        "--sections",
        type=lambda text: {int(n) for n in text.split(",")},
        default={1, 2, 3, 4},
        metavar="N,N,...",
        help="which of the sections to run (default all)",
    )
    args = parser.parse_args()
    print(f"bench_security: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f} at start")
    with tempfile.TemporaryDirectory(prefix="bench-security-") as tmp:
        # each section is printed as soon as it is measured
        if 1 in args.sections:
            table = lockstep(args.repeats, Path(tmp))
            print_lockstep(table, args.repeats)
        if 2 in args.sections:
            pings = ping_pong(args.rounds, Path(tmp))
            print_ping_pong(pings, args.rounds)
        if 3 in args.sections and os.geteuid() == 0:
            print_three_hosts(*three_hosts(args.repeats, Path(tmp)))
        if 4 in args.sections:
            ladder = realtime_ladder(args.sizes, 2, Path(tmp))
            print_realtime(ladder, 2)
    print(f"\nload average {os.getloadavg()[0]:.2f} at the end", flush=True)


if __name__ == "__main__":
    main()
