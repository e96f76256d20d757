"""Who can open a session to a secure run's router (loopback): only a holder of a valid
certificate of the run's CA; and identities on disk are owner-only."""

from __future__ import annotations

import datetime
import json
import stat
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh

from deploy.acl import access_control
from deploy.identities import RunIdentities
from deploy.pki import Authority, issue, load_authority, new_authority, save_authority, write_identity, write_private
from protocol.keys import Keys
from protocol.transport import ACCESS_CONTROL, free_tcp_endpoint, zenoh_config
from protocol.zenoh_bus import ZenohBus

KEYS = Keys("secure-test")
ROBOTS = [0, 1, 2, 3]


def _identity(tmp: Path, authority: Authority, role: str, **issue_args: object) -> Path:
    cert, key = issue(authority, role, **issue_args)  # type: ignore[arg-type]
    path = write_identity(tmp / role, authority.cert_pem, cert, key)
    write_private(path / ACCESS_CONTROL, json.dumps(access_control(KEYS, ROBOTS)).encode())
    return path


@pytest.fixture
def router(tmp_path: Path) -> Iterator[tuple[str, Authority]]:
    authority = new_authority()
    endpoint = free_tcp_endpoint(protocol="tls")
    bus = ZenohBus(
        zenoh_config("router", listen=[endpoint], identity=_identity(tmp_path / "r", authority, "supervisor"))
    )
    try:
        yield endpoint, authority
    finally:
        bus.close()


def _client(endpoint: str, identity: Path | None) -> zenoh.Config:
    config = zenoh_config("client", connect=[endpoint], identity=identity)
    config.insert_json5("connect/timeout_ms", "2000")
    return config


def test_a_certificate_of_the_run_opens_a_session(router: tuple[str, Authority], tmp_path: Path) -> None:
    endpoint, authority = router
    bus = ZenohBus(_client(endpoint, _identity(tmp_path, authority, "robot-1")))
    try:
        assert len(list(bus.session.info.routers_zid())) == 1
    finally:
        bus.close()


def test_an_uncredentialed_session_cannot_open(router: tuple[str, Authority]) -> None:
    endpoint, _ = router
    for attempt in (endpoint.replace("tls/", "tcp/"), endpoint):  # plain TCP; TLS without a cert
        config = _client(attempt, None)
        config.insert_json5("transport/link/tls/verify_name_on_connect", "false")
        with pytest.raises(zenoh.ZError):
            zenoh.open(config)


def test_a_certificate_of_another_ca_is_refused(router: tuple[str, Authority], tmp_path: Path) -> None:
    endpoint, _ = router
    with pytest.raises(zenoh.ZError):
        zenoh.open(_client(endpoint, _identity(tmp_path, new_authority(), "robot-1")))


def test_an_expired_certificate_is_refused(router: tuple[str, Authority], tmp_path: Path) -> None:
    endpoint, authority = router
    past = datetime.datetime.now(datetime.UTC) - datetime.timedelta(days=3)
    with pytest.raises(zenoh.ZError):
        zenoh.open(_client(endpoint, _identity(tmp_path, authority, "robot-1", days=1, valid_from=past)))


def _mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


def test_identities_are_owner_only(tmp_path: Path) -> None:
    identities = RunIdentities(tmp_path / "keys", KEYS, ROBOTS)
    assert _mode(identities.base) == 0o700
    roles = sorted(p.name for p in identities.base.iterdir())
    assert roles == sorted(["supervisor", "world", "recorder", "robot-0", "robot-1", "robot-2", "robot-3"])
    for role in roles:
        directory = identities.directory(role)
        assert _mode(directory) == 0o700
        assert {p.name: _mode(p) for p in directory.iterdir()} == {
            "ca.pem": 0o600,
            "cert.pem": 0o600,
            "key.pem": 0o600,
            ACCESS_CONTROL: 0o600,
        }


def test_a_long_lived_ca_is_saved_owner_only_and_loaded_back(tmp_path: Path) -> None:
    authority = new_authority()
    save_authority(tmp_path / "ca", authority)
    assert _mode(tmp_path / "ca") == 0o700 and _mode(tmp_path / "ca" / "ca-key.pem") == 0o600
    assert load_authority(tmp_path / "ca").cert == authority.cert
    (tmp_path / "ca" / "ca-key.pem").chmod(0o644)
    with pytest.raises(ValueError, match="readable by others"):
        load_authority(tmp_path / "ca")
