"""``formations keys``: a long-lived CA and identity directories, owner-only; bad input exits 2."""

from __future__ import annotations

import json
import stat
import subprocess
import sys
from pathlib import Path

from deploy.pki import common_name

ROOT = Path(__file__).resolve().parent.parent.parent


def _formations(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "deploy.cli", *args], capture_output=True, text=True, timeout=60, cwd=ROOT
    )


def _mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


def test_init_and_issue_write_a_complete_owner_only_identity(tmp_path: Path) -> None:
    ca, robot = tmp_path / "ca", tmp_path / "robot-3"
    assert _formations("keys", "init", str(ca)).returncode == 0
    assert _mode(ca) == 0o700 and _mode(ca / "ca-key.pem") == 0o600
    result = _formations(
        "keys",
        "issue",
        str(ca),
        "robot-3",
        "--out",
        str(robot),
        "--host",
        "10.0.0.7",
        "--run",
        "lab",
        "--robots",
        "0,1,2,3",
    )
    assert result.returncode == 0, result.stderr
    assert {p.name: _mode(p) for p in robot.iterdir()} == {
        "ca.pem": 0o600,
        "cert.pem": 0o600,
        "key.pem": 0o600,
        "access_control.json": 0o600,
    }
    assert common_name((robot / "cert.pem").read_bytes()) == "robot-3"
    policy = json.loads((robot / "access_control.json").read_text())
    assert policy["default_permission"] == "deny"
    assert {"id": "robot-3", "cert_common_names": ["robot-3"]} in policy["subjects"]
    again = _formations("keys", "init", str(ca))
    assert again.returncode == 2 and "already there" in again.stderr


def test_bad_input_exits_2_with_the_fix(tmp_path: Path) -> None:
    ca = tmp_path / "ca"
    _formations("keys", "init", str(ca))
    bad_role = _formations("keys", "issue", str(ca), "robot-x", "--out", str(tmp_path / "x"))
    assert bad_role.returncode == 2 and "robot-<id>" in bad_role.stderr and "Traceback" not in bad_role.stderr
    (ca / "ca-key.pem").chmod(0o644)
    open_key = _formations("run", "fig9-diamond-column", "--ca", str(ca), "--duration", "1")
    assert open_key.returncode == 2 and "chmod 600" in open_key.stderr and "Traceback" not in open_key.stderr
    both = _formations(
        "run",
        "fig9-diamond-column",
        "--insecure",
        "--connect",
        "tcp/127.0.0.1:1",
        "--deploy",
        str(ROOT / "deploy" / "examples" / "three-hosts-netns.toml"),
    )
    assert both.returncode == 2 and "--deploy" in both.stderr
