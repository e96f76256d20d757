"""``formations keys``: a long-lived CA and identity directories for runs on several machines.

    formations keys init DIR [--days N]
    formations keys issue DIR ROLE --out IDENTITY [--host ADDR ...] [--run RUN --robots 0,1,2]

``init`` writes ``ca.pem`` and ``ca-key.pem`` (0600) into DIR (0700).  ``issue``
writes an identity directory for ROLE (``supervisor``, ``world``, ``recorder``,
``robot-<id>``) signed by that CA; with ``--run`` and ``--robots`` it also writes
the run's access-control policy, so the directory is complete for ``--keys``.
``formations run --ca DIR`` signs a run's own certificates with the same CA.
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path
from typing import Any

from deploy.acl import access_control
from deploy.pki import (
    CA_CERT,
    CERT,
    DEFAULT_DAYS,
    KeysError,
    issue,
    load_authority,
    new_authority,
    save_authority,
    write_identity,
    write_private,
)
from protocol.keys import Keys
from protocol.transport import ACCESS_CONTROL

ROLE = re.compile(r"^(supervisor|world|recorder|ctl|robot-\d+|router-[a-z][a-z0-9-]{0,14})$")


def add_keys_parser(sub: Any) -> None:
    keys = sub.add_parser(
        "keys",
        help="make a CA and the identities of a secure run",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    what = keys.add_subparsers(dest="keys_command", required=True, metavar="ACTION")
    init = what.add_parser("init", help="a new CA in DIR (ca.pem, ca-key.pem)")
    init.add_argument("dir", type=Path, metavar="DIR")
    init.add_argument("--days", type=int, default=365, help="validity (default 365)")
    iss = what.add_parser("issue", help="an identity directory for one role")
    iss.add_argument("dir", type=Path, metavar="DIR", help="the CA's directory (keys init)")
    iss.add_argument("role", help="supervisor, world, recorder, ctl or robot-<id>")
    iss.add_argument("--out", type=Path, required=True, metavar="IDENTITY")
    iss.add_argument(
        "--host",
        action="append",
        default=[],
        metavar="ADDR",
        help="an address or name the process listens on (repeatable; loopback always)",
    )
    iss.add_argument("--days", type=int, default=DEFAULT_DAYS, help=f"validity (default {DEFAULT_DAYS})")
    iss.add_argument("--run", help="the run's name, to write its access-control policy")
    iss.add_argument("--robots", help="the run's robot ids, e.g. 0,1,2,3 (with --run)")


def keys_command(args: argparse.Namespace) -> int:
    if args.keys_command == "init":
        if (args.dir / CA_CERT).exists():
            raise KeysError(f"{args.dir / CA_CERT}: a CA is already there; choose another DIR")
        save_authority(args.dir, new_authority(f"formations CA {args.dir.resolve().name}", args.days))
        print(f"CA in {args.dir} (ca.pem, ca-key.pem: keep ca-key.pem on this machine only)")
        return 0
    if not ROLE.match(args.role):
        raise KeysError(f"role {args.role!r}: expected supervisor, world, recorder, ctl, robot-<id> or router-<host>")
    if (args.run is None) != (args.robots is None):
        raise KeysError("--run and --robots go together (the policy names the run's robots)")
    authority = load_authority(args.dir)
    cert_pem, key_pem = issue(authority, args.role, args.host, args.days)
    write_identity(args.out, authority.cert_pem, cert_pem, key_pem)
    if args.run is not None:
        try:
            robots = [int(r) for r in args.robots.split(",") if r.strip()]
            keys = Keys(args.run)
        except ValueError as error:
            raise KeysError(f"--run/--robots: {error}") from None
        write_private(args.out / ACCESS_CONTROL, json.dumps(access_control(keys, robots), indent=1).encode())
    print(f"{args.role}: {args.out / CERT} (give the process `--keys {args.out}`)")
    return 0
