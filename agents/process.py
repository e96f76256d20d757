"""One robot as its own OS process: ``formations agent --id N`` or ``python -m agents``.

It fetches the run's configuration from ``run/config``, declares its
liveliness token, and runs its node until the world announces the end (or
SIGTERM / Ctrl-C).  It subscribes to its own keys and its leader's state only.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import sys
from collections.abc import Sequence

from agents.node import AgentNode
from agents.params import Params
from protocol.codec import CodecError, decode
from protocol.keys import Keys
from protocol.messages import Control, RunConfig
from protocol.transport import (
    RECORDER_WAIT_S,
    add_transport_arguments,
    config_from_args,
    mesh_peers,
    stop_on_signals,
)
from protocol.zenoh_bus import ZenohBus

log = logging.getLogger("agent")


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="formations agent", description=__doc__)
    p.add_argument("--id", type=int, required=True, help="this robot's id in the team")
    p.add_argument("--run", required=True, help="the run's name (its keys live under formations/RUN/)")
    p.add_argument(
        "--mode",
        choices=["lockstep", "realtime"],
        default="lockstep",
        help="lockstep: wait for the leader's state of each tick; realtime: use the freshest",
    )
    p.add_argument("--no-diag", action="store_true", help="publish no diagnostics")
    add_transport_arguments(p)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO, format=f"agent {args.id}: %(message)s")
    keys = Keys(args.run)
    done = stop_on_signals()
    bus = ZenohBus(config_from_args(args))
    try:
        config = decode(bus.fetch(keys.run_config()), RunConfig)
        params = Params(**config.params)  # type: ignore[arg-type]
        # what a stopped process must not lose (zenoh-ext's cache and recovery; deploy/acl.py):
        # in lockstep one command and one sense are ever in flight
        bus.keep(keys.cmd(args.id), 1)
        bus.recover(keys.sense(args.id))
        node = AgentNode(
            bus, keys, args.id, config, params, lockstep=args.mode == "lockstep", diagnostics=not args.no_diag
        )

        def on_control(key: str, payload: bytes) -> None:
            try:
                if decode(payload, Control).action == "end":
                    done.set()
            except CodecError as error:
                node.malformed.note(key, error)

        def on_liveliness(key: str, alive: bool) -> None:
            with contextlib.suppress(ValueError):
                node.on_liveliness(int(key.rsplit("/", 1)[1]), alive)

        bus.subscribe(keys.control(), on_control)
        bus.watch_liveliness(keys.alive("robot", "*"), on_liveliness)
        bus.go_live(keys.alive("robot", args.id), mesh_peers(args, len(config.robots)))
        while not done.wait(0.5):
            pass
        node.close()
        bus.await_gone(keys.alive("recorder"), RECORDER_WAIT_S)  # its last diag may be in flight
    except (TimeoutError, CodecError, ValueError) as error:
        print(f"agent {args.id}: {error}", file=sys.stderr)
        return 1
    finally:
        bus.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
