"""The worked example of docs/api.md, as a script and as a notebook, run headless."""

from __future__ import annotations

import runpy
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "docs" / "examples"


@pytest.mark.multiprocess
def test_the_leader_loss_script_runs_and_draws_its_picture(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    module = runpy.run_path(str(EXAMPLES / "leader-loss.py"))
    assert module["main"]([str(tmp_path / "loss.png")]) == 0
    printed = capsys.readouterr().out
    assert "complete: True, collisions: 0" in printed
    assert (tmp_path / "loss.png").stat().st_size > 10_000


@pytest.mark.multiprocess
def test_the_leader_loss_notebook_runs_headless(tmp_path: Path) -> None:
    import nbformat
    from nbclient import NotebookClient

    notebook = nbformat.read(EXAMPLES / "leader-loss.ipynb", as_version=4)
    NotebookClient(
        notebook, timeout=300, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}
    ).execute()
    outputs = [o for cell in notebook.cells if cell.cell_type == "code" for o in cell.get("outputs", [])]
    assert not [o for o in outputs if o.output_type == "error"]
    text = "".join(o.get("text", "") for o in outputs if o.output_type == "stream")
    assert "complete: True, collisions: 0" in text
    assert any("image/png" in o.get("data", {}) for o in outputs)  # the figure
    assert (tmp_path / "leader-loss.png").stat().st_size > 10_000


def test_the_notebook_is_committed_with_its_outputs() -> None:
    """docs/examples/leader-loss.ipynb as executed headless (nbclient): its figure, its printed
    lines, no error, and the API version it ran with is this one (re-run it when that changes)."""
    import nbformat

    import formations

    notebook = nbformat.read(EXAMPLES / "leader-loss.ipynb", as_version=4)
    code = [cell for cell in notebook.cells if cell.cell_type == "code"]
    assert all(cell.get("execution_count") for cell in code)  # every cell ran, in order
    assert [cell.execution_count for cell in code] == list(range(1, len(code) + 1))
    outputs = [o for cell in code for o in cell.get("outputs", [])]
    assert outputs and not [o for o in outputs if o.output_type == "error"]
    text = "".join(o.get("text", "") for o in outputs if o.output_type == "stream")
    assert f" {formations.API_VERSION}\n" in text and "complete: True, collisions: 0" in text
    assert any("image/png" in o.get("data", {}) for o in outputs)  # the figure
    assert (EXAMPLES / "leader-loss.png").stat().st_size > 10_000  # and its picture, committed
