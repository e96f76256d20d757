"""A run's identities: a certificate authority and one certificate per process (design.md 3.1).

Every process of a secure run holds a certificate of the run's CA whose common
name is its role: ``supervisor``, ``world``, ``recorder`` or ``robot-<id>``.
zenoh's mutual TLS admits only holders of such a certificate, and its access
control (deploy/acl.py) tells the roles apart by that common name.

On disk an identity is a directory, owner-only (0700), holding ``ca.pem`` (the
CA's certificate), ``cert.pem`` and ``key.pem`` (0600) and the access-control
policy ``access_control.json``.  A process is given the path of its own
directory and nothing else: no key travels on a command line or in the
environment.  The CA's private key stays in the supervisor's memory for a run's
own CA, or in ``ca-key.pem`` (0600) of a directory made by ``formations keys init``.
"""

from __future__ import annotations

import datetime
import ipaddress
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

CA_CERT, CA_KEY = "ca.pem", "ca-key.pem"
CERT, KEY = "cert.pem", "key.pem"
DEFAULT_DAYS = 7
"""A run's own certificates are valid for a week (a run lasts minutes)."""
LOOPBACK = ("127.0.0.1", "localhost")


class KeysError(ValueError):
    """A key directory is missing, unreadable or not owner-only; the message names the file."""


CTL_ROLE = "ctl"
"""The role of ``formations ctl``: it may ask the supervisor for live actions, nothing else."""


def role_of_robot(robot: int) -> str:
    return f"robot-{robot}"


def roles(robots: Sequence[int]) -> list[str]:
    """Every role of a run with these robots."""
    return ["supervisor", "world", "recorder", *(role_of_robot(r) for r in robots)]


@dataclass(frozen=True)
class Authority:
    """A certificate authority: its private key and its self-signed certificate."""

    key: ec.EllipticCurvePrivateKey
    cert: x509.Certificate

    @property
    def cert_pem(self) -> bytes:
        return self.cert.public_bytes(serialization.Encoding.PEM)


def _now() -> datetime.datetime:
    return datetime.datetime.now(datetime.UTC)


def new_authority(name: str = "formations run CA", days: int = DEFAULT_DAYS) -> Authority:
    """A fresh EC P-256 CA, valid from a minute ago for ``days`` days."""
    key = ec.generate_private_key(ec.SECP256R1())
    subject = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, name)])
    now = _now()
    cert = (
        x509.CertificateBuilder()
        .subject_name(subject)
        .issuer_name(subject)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - datetime.timedelta(minutes=1))
        .not_valid_after(now + datetime.timedelta(days=days))
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(
            x509.KeyUsage(
                digital_signature=True,
                key_cert_sign=True,
                crl_sign=True,
                content_commitment=False,
                key_encipherment=False,
                data_encipherment=False,
                key_agreement=False,
                encipher_only=False,
                decipher_only=False,
            ),
            critical=True,
        )
        .sign(key, hashes.SHA256())
    )
    return Authority(key, cert)


def _san(hosts: Sequence[str]) -> x509.SubjectAlternativeName:
    names: list[x509.GeneralName] = []
    for host in dict.fromkeys([*LOOPBACK, *hosts]):
        try:
            names.append(x509.IPAddress(ipaddress.ip_address(host)))
        except ValueError:
            names.append(x509.DNSName(host))
    return x509.SubjectAlternativeName(names)


def issue(
    authority: Authority,
    role: str,
    hosts: Sequence[str] = (),
    days: int = DEFAULT_DAYS,
    valid_from: datetime.datetime | None = None,
) -> tuple[bytes, bytes]:
    """(certificate PEM, private key PEM) for ``role`` (its common name), signed by ``authority``.

    Its subject alternative names are loopback and ``hosts``: every process listens (a peer
    of a mesh is dialled by the others), and TLS checks the dialled address against them."""
    key = ec.generate_private_key(ec.SECP256R1())
    start = valid_from or _now() - datetime.timedelta(minutes=1)
    cert = (
        x509.CertificateBuilder()
        .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, role)]))
        .issuer_name(authority.cert.subject)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(start)
        .not_valid_after(start + datetime.timedelta(days=days))
        .add_extension(_san(hosts), critical=False)
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(
            x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]), critical=False
        )
        .sign(authority.key, hashes.SHA256())
    )
    key_pem = key.private_bytes(
        serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()
    )
    return cert.public_bytes(serialization.Encoding.PEM), key_pem


def private_dir(path: Path) -> Path:
    """``path`` as a directory only its owner can enter (0700), made if missing."""
    path.mkdir(mode=0o700, parents=True, exist_ok=True)
    os.chmod(path, 0o700)
    return path


def write_private(path: Path, data: bytes) -> None:
    """Write ``data`` to a file created owner-only (0600): never readable by others, not even
    for a moment."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    try:
        os.fchmod(fd, 0o600)
        os.write(fd, data)
    finally:
        os.close(fd)


def write_identity(directory: Path, ca_pem: bytes, cert_pem: bytes, key_pem: bytes) -> Path:
    """An identity directory: ``ca.pem``, ``cert.pem``, ``key.pem``, all owner-only."""
    private_dir(directory)
    write_private(directory / CA_CERT, ca_pem)
    write_private(directory / CERT, cert_pem)
    write_private(directory / KEY, key_pem)
    return directory


def save_authority(directory: Path, authority: Authority) -> None:
    """A long-lived CA: ``ca.pem`` and ``ca-key.pem`` in an owner-only directory."""
    private_dir(directory)
    key_pem = authority.key.private_bytes(
        serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()
    )
    write_private(directory / CA_KEY, key_pem)
    write_private(directory / CA_CERT, authority.cert_pem)


def _read_owner_only(path: Path) -> bytes:
    try:
        mode = path.stat().st_mode
        data = path.read_bytes()
    except OSError as error:
        raise KeysError(f"{path}: cannot read ({error.strerror})") from None
    if mode & 0o077:
        raise KeysError(f"{path}: readable by others (mode {mode & 0o777:o}); fix it with `chmod 600 {path}`")
    return data


def load_authority(directory: Path) -> Authority:
    """The CA of ``formations keys init DIR``."""
    key = serialization.load_pem_private_key(_read_owner_only(directory / CA_KEY), password=None)
    if not isinstance(key, ec.EllipticCurvePrivateKey):
        raise KeysError(f"{directory / CA_KEY}: not an EC private key")
    try:
        cert = x509.load_pem_x509_certificate((directory / CA_CERT).read_bytes())
    except (OSError, ValueError) as error:
        raise KeysError(f"{directory / CA_CERT}: not a readable certificate ({error})") from None
    return Authority(key, cert)


def common_name(cert_pem: bytes) -> str:
    """The common name of a PEM certificate."""
    cert = x509.load_pem_x509_certificate(cert_pem)
    return str(cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value)
