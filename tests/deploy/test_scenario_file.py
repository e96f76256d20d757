"""Scenario files: bad input names the file, the field and the fix."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from deploy.cli import main
from deploy.scenario import ScenarioError, load_scenario, paper_scenarios, parse_scenario

GOOD = """
[scenario]
duration_s = 10
[team]
count = 2
start = [[0.0, 0.0, 0.0], [-0.7, 0.0, 0.0]]
[arena]
bounds = [-5.0, -5.0, 5.0, 5.0]
[target]
at = [4.0, 0.0]
[[phase]]
at_s = 0
formation = "column"
converge_within_s = 5
"""


def _error(text: str, tmp_path: Path) -> str:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ScenarioError) as info:
        load_scenario(str(path))
    message = str(info.value)
    assert str(path) in message  # always names the file
    return message


def test_good_scenario_parses() -> None:
    scenario = parse_scenario(GOOD)
    assert scenario.ticks == 200
    assert [r.kind for r in scenario.phases[0].relations] == [None, "column"]


def test_every_shipped_scenario_parses() -> None:
    for name in paper_scenarios():
        load_scenario(name)


def test_misspelt_field_gets_a_suggestion(tmp_path: Path) -> None:
    message = _error(GOOD.replace("duration_s", "duraton_s"), tmp_path)
    assert "scenario.duraton_s" in message and "did you mean 'duration_s'" in message


def test_misspelt_formation_and_section(tmp_path: Path) -> None:
    assert "did you mean 'column'" in _error(GOOD.replace('"column"', '"colum"'), tmp_path)
    assert "did you mean 'target'" in _error(GOOD.replace("[target]", "[targte]"), tmp_path)


def test_unknown_parameter_points_to_the_table(tmp_path: Path) -> None:
    message = _error(GOOD + "[params]\nk_coll = 2.0\n", tmp_path)
    assert "params.k_coll" in message and "did you mean 'k_col'" in message


def test_wrong_type_and_missing_field(tmp_path: Path) -> None:
    assert "team.count: expected int" in _error(GOOD.replace("count = 2", 'count = "two"'), tmp_path)
    message = _error(GOOD.replace("duration_s = 10\n", ""), tmp_path)
    assert "scenario.duration_s: missing" in message


def test_negative_virtual_gap_is_rejected(tmp_path: Path) -> None:
    text = GOOD.replace(
        'formation = "column"',
        'relations = [{robot = 0}, {robot = 1, leader = 0, kind = "oblique", d = 0.5, theta_deg = 80}]',
    )
    message = _error(text, tmp_path)
    assert "phase[0]" in message and "negative virtual gap" in message and "theta" in message


def test_unknown_scenario_name_suggests() -> None:
    with pytest.raises(ScenarioError, match="did you mean 'fig6-line'"):
        load_scenario("fig6-lin")


def test_cli_json_has_the_documented_fields(capsys: pytest.CaptureFixture[str]) -> None:
    assert (
        main(
            [
                "run",
                "fig9-diamond-column",
                "--mode",
                "inprocess",
                "--no-record",
                "--json",
                "--quiet",
                "--duration",
                "25",
            ]
        )
        == 0
    )
    summary = json.loads(capsys.readouterr().out)
    for key in ("scenario", "mode", "seed", "ticks", "wall_s", "collisions", "min_separation_m", "phases"):
        assert key in summary
    assert summary["ticks"] == 500 and summary["mode"] == "inprocess"
    assert [p["formation"] for p in summary["phases"]] == ["line", "diamond"]
    for phase in summary["phases"]:
        for key in ("start_s", "converged", "settling_s", "final_error_m", "max_error_after_settle_m"):
            assert key in phase


def test_no_record_outside_inprocess_is_refused(capsys: pytest.CaptureFixture[str]) -> None:
    # a distributed run is measured from its recording: silently recording anyway would mislead
    assert main(["run", "fig9-diamond-column", "--no-record", "--quiet"]) == 2
    assert "--no-record works with --mode inprocess only" in capsys.readouterr().err


def test_cli_bad_file_exits_2_with_the_message(tmp_path: Path) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(GOOD.replace("count = 2", "count = 3"))
    result = subprocess.run(
        [sys.executable, "-m", "deploy.cli", "run", str(path)], capture_output=True, text=True, timeout=60
    )
    assert result.returncode == 2
    assert "team.start" in result.stderr and "3 robots" in result.stderr


@pytest.mark.parametrize(
    "command", ["run", "report", "render", "sweep", "scenarios", "params", "layout", "world", "agent", "record"]
)
def test_every_command_has_help(command: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_info:
        main([command, "--help"])
    assert exit_info.value.code == 0
    assert f"formations {command}" in capsys.readouterr().out


def test_the_documented_parameter_table_is_the_code_s(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["params", "--markdown"]) == 0
    table = capsys.readouterr().out.strip()
    page = (Path(__file__).resolve().parents[2] / "docs" / "parameters.md").read_text()
    assert table in page, "docs/parameters.md's table is stale: paste `formations params --markdown`"
