"""The code base is lint-clean, formatted and type-clean (ruff and mypy from the test extra)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
PACKAGES = ["protocol", "agents", "world", "recording", "deploy", "benchmarks", "formations"]


def _tool(name: str, *args: str) -> subprocess.CompletedProcess[str]:
    exe = BIN / name
    if not exe.exists():
        pytest.fail(
            f"{name} is not installed next to {sys.executable}: install the test extra (pip install -e '.[test]')"
        )
    return subprocess.run([str(exe), *args], cwd=ROOT, capture_output=True, text=True, timeout=600)


def test_ruff_check_is_clean() -> None:
    done = _tool("ruff", "check", ".")
    assert done.returncode == 0, done.stdout + done.stderr


def test_ruff_format_leaves_every_file_unchanged() -> None:
    done = _tool("ruff", "format", "--check", ".")
    assert done.returncode == 0, "run `ruff format .`:\n" + done.stdout + done.stderr


def test_mypy_strict_is_clean() -> None:
    done = _tool("mypy", *PACKAGES)
    assert done.returncode == 0, done.stdout + done.stderr
