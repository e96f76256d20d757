"""``formations run --quiet``: nothing on stderr but warnings and errors. A lockstep run whose
robot 1 is killed at 2 s prints the kill and the loss, and none of the processes started or
the robots that appeared; without --quiet it prints those too."""

from __future__ import annotations

from pathlib import Path

import pytest

from deploy.cli import main

pytestmark = pytest.mark.multiprocess
KILL = Path(__file__).resolve().parents[1] / "cases" / "column-kill.toml"


def _stderr(tmp_path: Path, capfd: pytest.CaptureFixture[str], *options: str) -> str:
    case = tmp_path / "kill.toml"
    case.write_text(KILL.read_text().replace("at_s = 15", "at_s = 2"))  # the case, killed sooner
    main(["run", str(case), "--duration", "4", "--out", str(tmp_path / "run.mcap"), *options])
    return capfd.readouterr().err


def test_quiet_prints_warnings_only(tmp_path: Path, capfd: pytest.CaptureFixture[str]) -> None:
    err = _stderr(tmp_path, capfd, "--quiet")
    assert "killed agent 1" in err and "robot 1 is gone" in err, err
    assert "started" not in err and "appeared" not in err and "t = " not in err, err


def test_without_quiet_the_info_lines_are_there(tmp_path: Path, capfd: pytest.CaptureFixture[str]) -> None:
    err = _stderr(tmp_path, capfd)
    assert "started world" in err and "robot 0 appeared" in err and "killed agent 1" in err, err
