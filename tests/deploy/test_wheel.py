"""The wheel: built, installed in a fresh venv, and run from another folder (package data included)."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _run(argv: list[str], cwd: Path, timeout_s: float = 600) -> str:
    done = subprocess.run(argv, cwd=cwd, capture_output=True, text=True, timeout=timeout_s)
    assert done.returncode == 0, (
        f"{' '.join(argv)} exited {done.returncode}:\n{done.stdout[-2000:]}\n{done.stderr[-2000:]}"
    )
    return done.stdout


@pytest.mark.multiprocess
def test_the_wheel_installs_and_runs_a_scenario_from_another_folder(tmp_path: Path) -> None:
    source = tmp_path / "source"  # a copy, so that no stale build/ of the checkout goes into the wheel
    skip = shutil.ignore_patterns(".*", "build", "runs", "test-artifacts", "*.egg-info", "__pycache__", "*.mcap")
    shutil.copytree(ROOT, source, ignore=skip)
    dist = tmp_path / "dist"
    _run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", str(source), "-w", str(dist)], cwd=tmp_path)
    (wheel,) = dist.glob("attractor_formations-*.whl")
    _run([sys.executable, "-m", "venv", str(tmp_path / "venv")], cwd=tmp_path)
    _run([str(tmp_path / "venv/bin/pip"), "install", "-q", str(wheel)], cwd=tmp_path)
    formations = str(tmp_path / "venv/bin/formations")
    work = tmp_path / "elsewhere"
    work.mkdir()
    assert "fig9-diamond-column" in _run([formations, "scenarios"], cwd=work)
    _run([formations, "layout", "--out", "layout.json"], cwd=work)
    assert (work / "layout.json").stat().st_size > 1000
    _run(
        [formations, "run", "fig6-line", "--mode", "inprocess", "--duration", "2", "--quiet", "--out", "run.mcap"],
        cwd=work,
    )
    assert "fig6-line" in _run([formations, "report", "run.mcap"], cwd=work)
