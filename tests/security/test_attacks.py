"""A hostile process on the run's host changes nothing in a secure run (design.md 3.1).

The attackers learn the run's name and every endpoint from the children's
/proc/PID/cmdline, as any local user can, and forge the messages of
tests/security/attacker.py during a lockstep fig9 run.  The same attack on an
``insecure`` run changes its truth: the check can fail.  Every process a test
starts is stopped by that test, by PID.
"""

from __future__ import annotations

import json
import re
import stat
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pytest

from deploy.acl import access_control
from deploy.pki import Authority, issue, new_authority, write_identity, write_private
from deploy.runconfig import scenario_params
from deploy.runner import run_scenario
from deploy.scenario import load_scenario
from deploy.supervisor import SupervisorError, run_distributed
from protocol.keys import Keys
from protocol.transport import ACCESS_CONTROL
from recording.reader import RecordedMessage, iter_messages, read_recording

pytestmark = pytest.mark.multiprocess
ATTACKER = Path(__file__).with_name("attacker.py")
SCENARIO = "fig9-diamond-column"
OUTSIDERS = ("outsider-client", "outsider-peer")


def _cmdline(pid: int) -> list[str]:
    return Path(f"/proc/{pid}/cmdline").read_bytes().decode().split("\0")


def _after(argv: list[str], option: str) -> list[str]:
    return [argv[i + 1] for i, a in enumerate(argv[:-1]) if a == option]


class Attack:
    """Started when the supervisor announces the world: attackers from what /proc shows."""

    def __init__(
        self, tmp: Path, authority: Authority | None, robots: list[int], outsiders: tuple[str, ...] = OUTSIDERS
    ) -> None:
        self.tmp, self.authority, self.robots, self.outsiders = tmp, authority, robots, outsiders
        self.attackers: list[tuple[str, subprocess.Popen[bytes], Path]] = []
        self.children: list[int] = []
        self.proc_text: dict[int, bytes] = {}

    def announce(self, text: str) -> None:
        found = re.search(r"started (.+?) \(pid (\d+)\)", text)
        if not found:
            return
        pid = int(found.group(2))
        self.children.append(pid)
        self.proc_text[pid] = Path(f"/proc/{pid}/cmdline").read_bytes() + Path(f"/proc/{pid}/environ").read_bytes()
        if found.group(1) == "world":
            self._launch()

    def _launch(self) -> None:
        endpoints: list[str] = []
        run = ""
        for pid in self.children:
            argv = _cmdline(pid)
            run = _after(argv, "--run")[0]
            endpoints += _after(argv, "--connect") + _after(argv, "--listen")
        endpoints = list(dict.fromkeys(endpoints))
        self.endpoints = endpoints
        kinds = [(name, ["--mode", name.removeprefix("outsider-")]) for name in self.outsiders]
        if self.authority is not None:  # a valid certificate of another role
            cert, key = issue(self.authority, "robot-3")
            identity = write_identity(self.tmp / "stolen-robot-3", self.authority.cert_pem, cert, key)
            write_private(identity / ACCESS_CONTROL, json.dumps(access_control(Keys(run), self.robots)).encode())
            kinds.append(("robot-3", ["--mode", "peer", "--keys", str(identity)]))
        for name, extra in kinds:
            report = self.tmp / f"{name}.json"
            argv = [
                sys.executable,
                str(ATTACKER),
                "--run",
                run,
                "--seconds",
                "25",
                "--report",
                str(report),
                *extra,
                *[a for e in endpoints for a in ("--connect", e)],
            ]
            self.attackers.append((name, subprocess.Popen(argv, stderr=subprocess.DEVNULL), report))

    def stop(self) -> dict[str, dict[str, object]]:
        reports = {}
        for name, process, report in self.attackers:
            try:
                process.wait(timeout=40)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()
            reports[name] = json.loads(report.read_text()) if report.exists() else {}
        return reports


def _run_attacked(
    tmp: Path, secure: bool, mode: str = "lockstep", outsiders: tuple[str, ...] = OUTSIDERS
) -> tuple[Path, dict[str, object] | str, Attack, dict[str, dict[str, object]]]:
    """The recording, the summary (or the supervisor's error), the attack, its reports."""
    scenario = load_scenario(SCENARIO)
    authority = new_authority() if secure else None
    attack = Attack(tmp, authority, [r.id for r in scenario.robots], outsiders)
    out = tmp / "attacked.mcap"
    outcome: dict[str, object] | str
    try:
        outcome = run_distributed(
            scenario,
            scenario_params(scenario),
            mode=mode,
            out=out,
            announce=attack.announce,
            secure=secure,
            authority=authority,
            extra_args={"world": ["--speed", "4"]} if mode == "realtime" else None,
        ).summary
    except SupervisorError as error:
        outcome = str(error)
    finally:
        reports = attack.stop()
    return out, outcome, attack, reports


def _events(path: Path) -> list[str]:
    return [
        m.data.decode(errors="replace")
        for m in iter_messages(path)
        if isinstance(m, RecordedMessage) and m.topic in ("/run/event", "/events")
    ]


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, object]]:
    scenario = load_scenario(SCENARIO)
    out = tmp_path_factory.mktemp("reference") / "inprocess.mcap"
    return out, run_scenario(scenario, scenario_params(scenario), out=out).summary


def test_the_attackers_change_nothing_in_a_secure_run(
    tmp_path: Path, reference: tuple[Path, dict[str, object]]
) -> None:
    out, summary, attack, reports = _run_attacked(tmp_path, secure=True)
    assert isinstance(summary, dict), summary
    assert all(e.startswith("tls/") for e in attack.endpoints), attack.endpoints
    # the outsiders: no session as a client, no link as a peer; the stolen robot-3 is in
    assert reports["outsider-client"]["opened"] is False, reports
    assert reports["outsider-peer"]["links"] == 0, reports
    assert reports["robot-3"]["opened"] and int(reports["robot-3"]["links"]) > 0, reports  # type: ignore[call-overload]
    assert int(reports["robot-3"]["sent"]) > 10_000 and int(reports["robot-3"]["ticks_seen"]) > 100, reports  # type: ignore[call-overload]
    recording, expected = read_recording(out), read_recording(reference[0])
    assert recording.complete and len(recording.truths) == len(expected.truths)
    assert recording.truths == expected.truths  # bit for bit
    assert summary["phases"] == reference[1]["phases"]
    assert not any("robot 7" in text for text in _events(out))
    assert recording.truths[-1].malformed == 0  # not even the junk reached the world


def test_in_realtime_the_attacked_team_converges_as_without_the_attackers(tmp_path: Path) -> None:
    """The criteria of tests/deploy/test_realtime_converges (4x clock): each phase within 0.1 D
    held 5 s, by 1.2 times its deadline, no collision."""
    out, summary, _, reports = _run_attacked(tmp_path, secure=True, mode="realtime")
    assert isinstance(summary, dict), summary
    assert reports["robot-3"]["opened"] and int(reports["robot-3"]["sent"]) > 1000, reports  # type: ignore[call-overload]
    assert read_recording(out).complete and summary["collisions"] == 0
    for phase in summary["phases"]:  # type: ignore[attr-defined]
        assert phase["converged"], phase
        assert phase["settling_s"] <= 1.2 * phase["deadline_s"], phase


def test_no_key_or_certificate_on_any_command_line_or_environment(tmp_path: Path) -> None:
    """Read from /proc while the children run; the key files are owner-only."""
    scenario = replace(load_scenario(SCENARIO), duration_s=5.0)
    seen: dict[int, bytes] = {}
    secrets: list[bytes] = []

    def announce(text: str) -> None:
        found = re.search(r"started .+? \(pid (\d+)\)", text)
        if not found:
            return
        pid = int(found.group(1))
        cmdline = Path(f"/proc/{pid}/cmdline").read_bytes()
        seen[pid] = cmdline + Path(f"/proc/{pid}/environ").read_bytes()
        (directory,) = _after(cmdline.decode().split("\0"), "--keys")
        for name in ("key.pem", "cert.pem"):
            body = (Path(directory) / name).read_bytes()
            secrets.extend(line for line in body.splitlines() if line and not line.startswith(b"-----"))
        assert stat.S_IMODE((Path(directory) / "key.pem").stat().st_mode) == 0o600
        assert stat.S_IMODE(Path(directory).stat().st_mode) == 0o700

    run_distributed(scenario, scenario_params(scenario), mode="lockstep", out=tmp_path / "p.mcap", announce=announce)
    assert len(seen) == len(scenario.robots) + 2 and secrets
    for pid, text in seen.items():
        assert b"-----BEGIN" not in text and b"PRIVATE KEY" not in text, pid
        assert not any(secret in text for secret in secrets), pid


def test_the_same_attack_changes_an_insecure_run(tmp_path: Path, reference: tuple[Path, dict[str, object]]) -> None:
    """The control: without security the outsider peer joins and its forgeries land (the check
    above can fail). It attacks alone: in an insecure run the outsider client's forged RunConfig
    can make a process exit, and end the run, before the peer has joined."""
    out, outcome, _, reports = _run_attacked(tmp_path, secure=False, outsiders=("outsider-peer",))
    assert reports["outsider-peer"]["opened"] and int(reports["outsider-peer"]["links"]) > 0, reports  # type: ignore[call-overload]
    if isinstance(outcome, str):  # e.g. an agent took the forged run/config and gave up
        assert "exited with status" in outcome, outcome
        return
    recording, expected = read_recording(out), read_recording(reference[0])
    assert recording.truths != expected.truths
