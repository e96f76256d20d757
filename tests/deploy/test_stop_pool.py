"""An atlas or sweep stopped by SIGTERM or Ctrl-C takes its worker processes with it."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest


def _children(pid: int) -> set[int]:
    found: set[int] = set()
    for task in Path(f"/proc/{pid}/task").iterdir():
        found |= {int(c) for c in (task / "children").read_text().split()}
    return found


def _alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except FileNotFoundError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


@pytest.mark.multiprocess
@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_stopping_an_atlas_stops_its_workers(tmp_path: Path, signum: signal.Signals) -> None:
    argv = [sys.executable, "-m", "deploy.cli", "atlas", "--cases", "6", "--families", "free", "--jobs", "2"]
    argv += ["--no-pictures", "--quiet", "--out", str(tmp_path / "atlas")]
    command = subprocess.Popen(argv, cwd=Path(__file__).resolve().parents[2], start_new_session=True)
    workers: set[int] = set()
    try:
        deadline = time.monotonic() + 60
        while len(workers) < 2 and time.monotonic() < deadline:
            workers = _children(command.pid)
            time.sleep(0.1)
        assert len(workers) >= 2, f"the atlas started {len(workers)} workers within 60 s"
        time.sleep(1.0)  # the workers are inside their first runs
        # as a terminal's Ctrl-C does, to the whole process group; SIGTERM to the command alone
        if signum == signal.SIGINT:
            os.killpg(command.pid, signum)
        else:
            command.send_signal(signum)
        command.wait(timeout=30)
        deadline = time.monotonic() + 10
        while any(_alive(w) for w in workers) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not [w for w in workers if _alive(w)], "a worker outlived the stopped atlas"
    finally:
        for pid in [command.pid, *workers]:
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)
        command.wait(timeout=10)
