"""Where the real viewer is: ../shared/viewer beside the repository (as CI checks it out),
or the folder named by FORMATIONS_VIEWER."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def viewer_dir() -> Path:
    """The folder with Lichtblick's web build, schema-check.cjs and check.mjs (skips if absent)."""
    path = Path(os.environ.get("FORMATIONS_VIEWER", REPO.parent / "shared" / "viewer"))
    if not (path / "schema-check.cjs").is_file():
        pytest.skip(f"no viewer at {path} (put ../shared/viewer beside the repository, or set FORMATIONS_VIEWER)")
    return path
