"""One transport helper for every process: zenoh's own ``--mode --connect --listen --config``.

Sessions never depend on multicast scouting: endpoints are explicit, loopback
by default.  The liveliness lease is short (1 s) so that a frozen or cut-off
process is seen gone within about a second (design.md, notes.md).

Peers use zenoh's low-latency unicast transport (a put is written to the link
by the publishing thread, not handed to a tx thread; zenoh requires QoS off
with it): it cut a ping-pong round trip from ~325 to ~256 us, and a 6-robot
mesh went from 437-484 to 495-521 ticks/s.  Clients and routers do not: over
the router it gained nothing in lockstep (428-436 either way) and cost an
80-robot realtime team 0.2-9.9 % of its commands (0-0.01 % without), the
router's fan-out then running in its receiving threads.  Shared memory is off:
a 16-robot truth crosses its 3 KB threshold, and a closing publisher's
payloads in flight were lost.  A ``--config`` file that names ``lowlatency``
or ``shared_memory`` keeps its own choice.
"""

from __future__ import annotations

import argparse
import json
import signal
import socket
import sys
import threading
from pathlib import Path
from types import FrameType

import zenoh

DEFAULT_LEASE_MS = 1000


def add_transport_arguments(parser: argparse.ArgumentParser, default_mode: str = "client") -> None:
    group = parser.add_argument_group("zenoh transport")
    group.add_argument(
        "--zmode",
        "--zenoh-mode",
        dest="zmode",
        default=default_mode,
        choices=["client", "peer", "router"],
        help=f"zenoh session mode (default {default_mode})",
    )
    group.add_argument(
        "--connect",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable)",
    )
    group.add_argument(
        "--listen",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="endpoint to listen on, e.g. tcp/127.0.0.1:0 (repeatable)",
    )
    group.add_argument(
        "--no-gossip",
        dest="gossip",
        action="store_false",
        help="peer mode: link only to the --connect endpoints (no gossip scouting)",
    )
    group.add_argument(
        "--config",
        dest="zconfig",
        type=Path,
        metavar="FILE",
        help="a zenoh JSON5 configuration file (the options above override it)",
    )
    group.add_argument(
        "--keys",
        dest="identity",
        type=Path,
        metavar="DIR",
        help="this process's identity directory (ca.pem, cert.pem, key.pem, "
        "access_control.json): mutual TLS and the run's access control; "
        "endpoints are then tls/...",
    )


def zenoh_config(
    mode: str = "client",
    connect: list[str] | None = None,
    listen: list[str] | None = None,
    config_file: Path | None = None,
    lease_ms: int = DEFAULT_LEASE_MS,
    gossip: bool = True,
    identity: Path | None = None,
) -> zenoh.Config:
    """A zenoh Config with scouting off, explicit endpoints, the low-latency transport for
    peers, and no shared memory; with ``identity``, mutual TLS only and its access control."""
    config = zenoh.Config.from_file(str(config_file)) if config_file else zenoh.Config()
    if identity is not None:
        secure(config, identity)
    named = config_file.read_text() if config_file else ""  # options the file sets itself
    if mode == "peer" and "lowlatency" not in named:
        config.insert_json5("transport/unicast/lowlatency", "true")
        config.insert_json5("transport/unicast/qos/enabled", "false")
    config.insert_json5("mode", json.dumps(mode))
    if "shared_memory" not in named:
        config.insert_json5("transport/shared_memory/enabled", "false")
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("scouting/gossip/enabled", json.dumps(gossip and mode != "client"))
    config.insert_json5("transport/link/tx/lease", str(lease_ms))
    config.insert_json5("transport/link/tx/keep_alive", "4")
    if connect:
        config.insert_json5("connect/endpoints", json.dumps(connect))
        # keep trying for a while: on a lossy link the first handshake may be lost
        config.insert_json5("connect/timeout_ms", "15000")
        config.insert_json5("connect/retry", "{period_init_ms: 200, period_max_ms: 1000, period_increase_factor: 2}")
    if listen:
        config.insert_json5("listen/endpoints", json.dumps(listen))
    elif mode == "peer":  # peers must listen, or the others cannot link to them (and a
        # router does not forward between peers): on loopback, a free port
        config.insert_json5("listen/endpoints", json.dumps([f"{scheme(identity)}/127.0.0.1:0"]))
    elif mode == "router":
        config.insert_json5("listen/endpoints", json.dumps([]))
    return config


RECORDER_WAIT_S = 15.0
"""At the end, how long a process keeps its session open for the recorder to finish."""


def mesh_peers(args: argparse.Namespace, robots: int) -> int:
    """The peers a process of a run with ``robots`` agents must be linked to before it goes
    live: in peer mode every other process of the run (the agents, the world, the recorder
    but itself); in client mode none (the router forwards everything)."""
    return robots + 1 if args.zmode == "peer" else 0


def config_from_args(args: argparse.Namespace, lease_ms: int = DEFAULT_LEASE_MS) -> zenoh.Config:
    """The process's Config; a missing or unreadable ``--keys`` directory exits with status 2."""
    try:
        return zenoh_config(
            args.zmode,
            args.connect,
            args.listen,
            args.zconfig,
            lease_ms=lease_ms,
            gossip=args.gossip,
            identity=args.identity,
        )
    except ValueError as error:
        print(f"formations: {error}", file=sys.stderr)
        raise SystemExit(2) from None


IDENTITY_FILES = {
    "root_ca_certificate": "ca.pem",
    "listen_certificate": "cert.pem",
    "listen_private_key": "key.pem",
    "connect_certificate": "cert.pem",
    "connect_private_key": "key.pem",
}
ACCESS_CONTROL = "access_control.json"


def scheme(identity: Path | None) -> str:
    """The link protocol of a session: ``tls`` with an identity, else ``tcp``."""
    return "tcp" if identity is None else "tls"


def secure(config: zenoh.Config, identity: Path) -> None:
    """Mutual TLS with the certificate and key in ``identity`` (peers must hold a valid
    certificate of the same CA), TLS links only, and the run's access control from
    ``identity/access_control.json``.  zenoh reads the key from its file: it never passes
    through the command line or the environment.

    ``close_link_on_expiration`` stays off: in zenoh 1.10.2 a session with it panics on close
    ("handle should be set"); an expired certificate is refused at the handshake anyway."""
    missing = [name for name in [*IDENTITY_FILES.values(), ACCESS_CONTROL] if not (identity / name).is_file()]
    if missing:
        raise ValueError(
            f"--keys {identity}: missing {', '.join(sorted(set(missing)))} (make them with `formations keys issue`)"
        )
    tls: dict[str, str | bool] = {field: str((identity / name).resolve()) for field, name in IDENTITY_FILES.items()}
    tls.update(enable_mtls=True, verify_name_on_connect=True)
    config.insert_json5("transport/link/tls", json.dumps(tls))
    config.insert_json5("transport/link/protocols", json.dumps(["tls"]))
    try:
        policy = json.loads((identity / ACCESS_CONTROL).read_text())
    except (OSError, json.JSONDecodeError) as error:
        raise ValueError(f"{identity / ACCESS_CONTROL}: not a readable JSON policy ({error})") from None
    config.insert_json5("access_control", json.dumps(policy))


def stop_on_signals() -> threading.Event:
    """An event set by SIGTERM or SIGINT: a process's main loop waits on it, then closes cleanly."""
    done = threading.Event()

    def stop(signum: int, frame: FrameType | None) -> None:
        done.set()

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    return done


def free_tcp_endpoint(host: str = "127.0.0.1", protocol: str = "tcp") -> str:
    """A TCP (or TLS over TCP) endpoint on a port that was free a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind((host, 0))
        port = probe.getsockname()[1]
    return f"{protocol}/{host}:{port}"
