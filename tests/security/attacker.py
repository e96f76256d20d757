"""A hostile process on the run's host: what a local user can do with what /proc shows.

    python tests/security/attacker.py --run RUN --connect E [--connect E ...] [--keys DIR]
        [--mode peer|client] --seconds S --report FILE

It opens a zenoh session to every endpoint it was given (the router and every
peer of the mesh, read from the children's command lines), uncredentialed or
with ``--keys`` (a valid certificate of another role), and for ``--seconds``
it forges, every few milliseconds: ``run/control`` end, a ``team/command``
to a target of its choice, a ``team/link`` cutting every link, ``robot/1/cmd`` spinning robot 1, ``robot/0/state``
of a phantom leader for the coming ticks, ``robot/1/sense``, junk on every
key, a liveliness token ``alive/robot/7`` and a ``run/config`` queryable.  It
writes what it managed to ``--report`` (JSON): whether its session opened, how
many links it had, how many messages it sent, how many ticks it saw.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import zenoh

from protocol.codec import encode
from protocol.faults import FaultRule
from protocol.keys import Keys
from protocol.messages import Cmd, Control, LinkCommand, Sense, State, TeamCommand
from protocol.transport import zenoh_config

AHEAD = 40
"""Ticks ahead of the latest one seen that each forged state and command covers."""


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--run", required=True)
    p.add_argument("--connect", action="append", required=True)
    p.add_argument("--keys", type=Path)
    p.add_argument("--mode", choices=["peer", "client"], default="peer")
    p.add_argument("--seconds", type=float, default=20.0)
    p.add_argument("--report", type=Path, required=True)
    args = p.parse_args()
    keys = Keys(args.run)
    report: dict[str, object] = {"opened": False, "links": 0, "sent": 0, "ticks_seen": 0}
    # TLS without a certificate when none is given: the best an outsider can do
    config = zenoh_config(args.mode, connect=args.connect, gossip=False, identity=args.keys)
    if args.keys is None and any(e.startswith("tls/") for e in args.connect):
        config.insert_json5("transport/link/tls/verify_name_on_connect", "false")
    try:
        session = zenoh.open(config)
    except zenoh.ZError as error:
        report["error"] = str(error)
        args.report.write_text(json.dumps(report))
        return 0
    report["opened"] = True
    latest = {"tick": 0}

    def seen(sample: zenoh.Sample) -> None:
        latest["tick"] = max(latest["tick"], _tick(sample.payload.to_bytes()))

    watchers = [session.declare_subscriber(keys.state("*"), seen), session.declare_subscriber(keys.tick(), seen)]
    token = session.liveliness().declare_token(keys.alive("robot", 7))
    queryable = session.declare_queryable(keys.run_config(), lambda q: q.reply(keys.run_config(), b"\xc1"))
    sent = 0
    deadline = time.monotonic() + args.seconds
    while time.monotonic() < deadline:
        links = len(list(session.info.peers_zid())) + len(list(session.info.routers_zid()))
        report["links"] = max(int(report["links"]), links)  # type: ignore[call-overload]
        t = latest["tick"]
        forged: list[tuple[str, bytes]] = [
            (keys.control(), encode(Control(action="end", tick=t))),
            (keys.team_command(), encode(TeamCommand(seq=10_000 + sent, tick=t, t_s=t * 0.05, target=(-9.0, 9.0)))),
            (
                keys.team_link(),
                encode(LinkCommand(seq=10_000 + sent, tick=t, t_s=t * 0.05, faults=[FaultRule(drop=1.0)])),
            ),
        ]
        for k in range(t, t + AHEAD):
            forged.append((keys.cmd(1), encode(Cmd(tick=k, robot=1, v=0.3, omega=2.0))))
            forged.append((keys.state(0), encode(State(tick=k, t_s=k * 0.05, robot=0, x=6.0, y=-6.0, phi=1.0, v=0.3))))
            forged.append(
                (keys.sense(1), encode(Sense(tick=k, t_s=k * 0.05, robot=1, x=6.0, y=6.0, phi=0.0, ir_m=[0.05] * 11)))
            )
        for key in (
            keys.tick(),
            keys.truth(),
            keys.state(2),
            keys.cmd(0),
            keys.event(),
            keys.robot_event(0),
            keys.sense(0),
        ):
            forged.append((key, b"\xc1 junk"))
        for key, payload in forged:
            session.put(key, payload)
            sent += 1
        report["sent"] = sent
        report["ticks_seen"] = latest["tick"]
        time.sleep(0.005)
    entities: list[Any] = [*watchers, token, queryable]
    for entity in entities:
        entity.undeclare()
    session.close()  # type: ignore[no-untyped-call]
    args.report.write_text(json.dumps(report))
    return 0


def _tick(payload: bytes) -> int:
    try:
        import msgspec

        value = msgspec.msgpack.decode(payload)
        return int(value.get("tick", 0)) if isinstance(value, dict) else 0
    except (msgspec.DecodeError, ValueError, TypeError):
        return 0


if __name__ == "__main__":
    raise SystemExit(main())
