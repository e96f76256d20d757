"""``formations ctl RUN ACTION ...``: live actions on a running run, from another terminal.

RUN is the run's recording (``runs/x.mcap``) or its state file (``runs/x.mcap.run.json``,
deploy/ctl_server.py), which names the router's endpoint and, in a secure run, the identity
the supervisor made for ``ctl``.  The action is a query on ``run/ctl``; the answer comes once
the supervisor has applied it, with the sim time it takes effect at.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from deploy.ctl_server import STATE_SUFFIX, state_path
from deploy.live_actions import LINK_FIELDS
from deploy.pki import CA_CERT, CERT, CTL_ROLE, common_name
from deploy.scenario import PROCESS_ACTIONS, ScenarioError
from protocol.keys import Keys
from protocol.transport import zenoh_config
from protocol.zenoh_bus import ZenohBus

ANSWER_TIMEOUT_S = 30.0
CONNECT_TIMEOUT_MS = 3000
"""How long ``ctl`` tries to open its session to the run's router (loopback or a LAN: a
refused TLS handshake or nothing listening ends it; the run's own processes try longer)."""


class CtlError(RuntimeError):
    """No answer from the run, or the run refused the action."""


class CtlRefused(CtlError):
    """The credentials cannot work: no identity for a secure run, one that is not ``ctl``, one
    of another CA, or a session the run's TLS refused (exit status 2)."""


def check_identity(state: dict[str, Any], identity: Path | None) -> None:
    """Refuse at once what the run's mutual TLS or access control would refuse after a wait:
    no identity for a secure run, one that is not the ``ctl`` role, one of another CA."""
    secure = any(str(e).startswith("tls/") for e in state["endpoints"])
    if identity is None:
        if secure:
            raise CtlRefused(
                f"run {state['run']} is secure (mutual TLS): ctl needs an identity; give --keys DIR "
                "(the ctl identity the run's supervisor made, or one `formations keys issue` made for role ctl)"
            )
        return
    try:
        role = common_name((identity / CERT).read_bytes())
        ca = (identity / CA_CERT).read_bytes()
    except (OSError, ValueError) as error:
        raise CtlRefused(f"--keys {identity}: not a readable identity ({error})") from None
    if role != CTL_ROLE:
        raise CtlRefused(
            f"--keys {identity}: the identity is {role!r}, not {CTL_ROLE!r}: the run's access control "
            "lets only the ctl identity ask; leave --keys out to use the run's"
        )
    own = Path(state["keys"]) / CA_CERT if state.get("keys") else None
    if own is not None and own.is_file() and own.read_bytes() != ca:
        raise CtlRefused(f"--keys {identity}: its CA is not run {state['run']}'s: the run's mutual TLS refuses it")


def add_ctl_parser(sub: Any) -> None:
    ctl = sub.add_parser(
        "ctl",
        help="act on a running run: kill, freeze, resume, restart, add a robot, switch, move the target, link faults",
        description="Live actions on a run started by `formations run` or `formations.start` (docs/api.md).",
    )
    ctl.add_argument("run", type=Path, metavar="RUN", help="the run's recording (RUN.mcap) or its RUN.mcap.run.json")
    ctl.add_argument(
        "--keys", type=Path, metavar="DIR", help="the identity to use (default: the one the run's supervisor made)"
    )
    ctl.add_argument("--timeout", type=float, default=ANSWER_TIMEOUT_S, metavar="S", help="longest wait for the answer")
    ctl.add_argument(
        "--at",
        type=float,
        metavar="T",
        help="lockstep: apply it while the world holds before the tick of T s (the same tick in every run; "
        "refused if the run is past it)",
    )
    actions = ctl.add_subparsers(dest="action", required=True, metavar="ACTION")
    for name in PROCESS_ACTIONS:
        actions.add_parser(name, help=f"{name} a robot's process").add_argument("robot", type=int)
    switch = actions.add_parser("switch", help="switch to a catalogue formation from the next tick on")
    switch.add_argument("formation")
    switch.add_argument(
        "--robots",
        type=lambda t: [int(v) for v in t.split(",")],
        metavar="I,J,...",
        help="these robots, the first leads",
    )
    switch.add_argument("--d", type=float, default=0.5, metavar="M", help="the gap between bodies (default 0.5 m)")
    target = actions.add_parser("target", help="move the team's target from the next tick on")
    target.add_argument("x", type=float)
    target.add_argument("y", type=float)
    add = actions.add_parser("add", help="a robot that is not in the scenario joins at (X, Y) (a spare id of the run)")
    add.add_argument("x", type=float)
    add.add_argument("y", type=float)
    add.add_argument("--heading", type=float, default=0.0, metavar="DEG", help="its heading (default 0 deg)")
    add.add_argument("--follows", type=int, metavar="I", help="the robot it follows (default: the highest-numbered)")
    add.add_argument("--d", type=float, default=0.5, metavar="M", help="the gap to it (default 0.5 m)")
    link = actions.add_parser(
        "link",
        help="a link fault on SENDER -> RECEIVER from the next tick on (a [[fault]] table), or --restore",
    )
    link.add_argument("sender", help="the leader's robot id (* for any)")
    link.add_argument("receiver", help="the follower's robot id (* for any)")
    for name in LINK_FIELDS:
        unit = "P" if name not in ("latency", "jitter") else "N"
        link.add_argument(f"--{name.replace('_', '-')}", type=float, metavar=unit)
    link.add_argument("--until", type=float, metavar="S", help="the fault ends at S s (default: the run's end)")
    link.add_argument("--restore", action="store_true", help="end every link fault rule on SENDER -> RECEIVER")
    actions.add_parser("status", help="the run's current tick")


def request_of(args: argparse.Namespace) -> dict[str, Any]:
    request = _action_request(args)
    if getattr(args, "at", None) is not None and args.action != "status":
        request["at_s"] = args.at
    return request


def _action_request(args: argparse.Namespace) -> dict[str, Any]:
    if args.action in PROCESS_ACTIONS:
        return {"action": args.action, "robot": args.robot}
    if args.action == "switch":
        return {"action": "switch", "formation": args.formation, "robots": args.robots, "d": args.d}
    if args.action == "target":
        return {"action": "target", "x": args.x, "y": args.y}
    if args.action == "add":
        return {
            "action": "add",
            "x": args.x,
            "y": args.y,
            "heading_deg": args.heading,
            "follows": args.follows,
            "d": args.d,
        }
    if args.action == "link":
        values = {name: getattr(args, name) for name in LINK_FIELDS if getattr(args, name) is not None}
        request = {"action": "link", "sender": args.sender, "receiver": args.receiver, "until_s": args.until}
        return request | values | ({"restore": True} if args.restore else {})
    return {"action": "status"}


def read_state(run: Path) -> dict[str, Any]:
    path = run if run.name.endswith(STATE_SUFFIX) else state_path(run)
    try:
        state: dict[str, Any] = json.loads(path.read_text())
    except FileNotFoundError:
        raise ScenarioError(
            f"{run}: no running run writes {path.name} there: give the recording of a run that is going"
        ) from None
    except (OSError, json.JSONDecodeError) as error:
        raise ScenarioError(f"{path}: not a run's state file ({error})") from None
    return state


def ask(state: dict[str, Any], request: dict[str, Any], keys: Path | None, timeout_s: float) -> dict[str, Any]:
    """The supervisor's answer to ``request``; CtlError if none comes (refused, or no run)."""
    identity = keys if keys is not None else (Path(state["keys"]) if state.get("keys") else None)
    check_identity(state, identity)
    try:
        config = zenoh_config("client", connect=list(state["endpoints"]), identity=identity)
        config.insert_json5("connect/timeout_ms", str(CONNECT_TIMEOUT_MS))
        bus = ZenohBus(config)
    except ValueError as error:  # an identity directory that lacks a file
        raise CtlRefused(str(error)) from None
    except Exception as error:  # noqa: BLE001 - zenoh's own error: the session did not open
        raise CtlRefused(
            f"cannot reach the run at {', '.join(state['endpoints'])} within {CONNECT_TIMEOUT_MS / 1000:g} s: "
            f"its TLS refused these credentials, or it has ended ({error})"
        ) from None
    try:
        for reply in bus.session.get(Keys(state["run"]).ctl(), payload=json.dumps(request).encode(), timeout=timeout_s):
            if reply.ok is not None:
                answer: dict[str, Any] = json.loads(reply.ok.payload.to_bytes())
                return answer
    finally:
        bus.close()
    raise CtlError(
        f"no answer from run {state['run']} within {timeout_s:g} s: it has ended, or refused these credentials"
    )


def ctl_command(args: argparse.Namespace) -> int:
    """``formations ctl``: 0 done, 2 a refused action or credentials (bad input), 3 no answer."""
    state = read_state(args.run)
    try:
        answer = ask(state, request_of(args), args.keys, args.timeout)
    except CtlRefused as error:
        raise ScenarioError(f"ctl: {error}") from None
    except CtlError as error:
        print(f"formations ctl: {error}")
        return 3
    if not answer.get("ok"):
        raise ScenarioError(f"ctl {args.action}: {answer.get('error')}")
    if args.action == "status":
        print(f"tick {answer['tick']} (t = {answer['t_s']:g} s)")
    else:
        print(f"{answer['text']}: at t = {answer['t_s']:g} s")
    return 0
