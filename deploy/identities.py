"""The identity directories of one secure run, made by the supervisor.

One owner-only directory per role under a private base directory, each with
the CA's certificate, the role's certificate and key (deploy/pki.py) and the
run's access-control policy (deploy/acl.py).  A child process is given the
path of its own directory (``--keys DIR``) and nothing else.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

from deploy.acl import access_control
from deploy.pki import Authority, issue, new_authority, private_dir, roles, write_identity, write_private
from protocol.keys import Keys
from protocol.transport import ACCESS_CONTROL


class RunIdentities:
    """Every role's identity directory for a run, under ``base`` (made owner-only)."""

    def __init__(
        self,
        base: Path,
        keys: Keys,
        robots: Sequence[int],
        authority: Authority | None = None,
        hosts: Sequence[str] = (),
        routers: Sequence[str] = (),
    ) -> None:
        self.base = private_dir(base)
        self.authority = authority or new_authority(f"formations run {keys.run}")
        self.hosts = list(hosts)
        self.policy = json.dumps(access_control(keys, robots, routers), indent=1).encode()
        self._made: dict[str, Path] = {}
        for role in [*roles(robots), *routers]:
            self.directory(role)

    def directory(self, role: str) -> Path:
        """``role``'s identity directory (made on first use)."""
        if role not in self._made:
            cert_pem, key_pem = issue(self.authority, role, self.hosts)
            path = write_identity(self.base / role, self.authority.cert_pem, cert_pem, key_pem)
            write_private(path / ACCESS_CONTROL, self.policy)
            self._made[role] = path
        return self._made[role]
