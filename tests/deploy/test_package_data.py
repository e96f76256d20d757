"""The scenarios and the Foxglove layout are package data, found without the source tree."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from deploy.cli import main
from deploy.scenario import SCENARIO_DIR, load_scenario, paper_scenarios
from recording.layout import LAYOUT


def test_the_scenarios_come_from_the_scenarios_package() -> None:
    import scenarios

    assert Path(scenarios.__file__).parent == SCENARIO_DIR
    assert "fig9-diamond-column" in paper_scenarios()
    assert len(load_scenario("fig6-line").robots) == 4


def test_layout_writes_the_shipped_layout(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "layout.json"
    assert main(["layout", "--out", str(out)]) == 0
    assert out.read_text() == LAYOUT.read_text()
    layout = json.loads(out.read_text())
    assert any(key.startswith("3D!") for key in layout["configById"]), "the layout has no 3D panel"


def test_layout_to_an_unwritable_path_exits_2(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["layout", "--out", "/proc/version"]) == 2
    assert "--out /proc/version" in capsys.readouterr().err


def test_layout_for_a_team_of_six_plots_six_robots(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "layout.json"
    assert main(["layout", "--robots", "6", "--out", str(out)]) == 0
    speed = json.loads(out.read_text())["configById"]["Plot!speed"]["paths"]
    assert [p["value"] for p in speed][-1] == "/world/truth.robots[:]{id==5}.v"
    assert len(speed) == 6


def test_layout_for_no_robots_exits_2(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["layout", "--robots", "0"]) == 2
    assert "--robots 0" in capsys.readouterr().err
