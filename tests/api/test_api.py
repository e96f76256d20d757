"""The Python API (docs/api.md): load, change, run and open, in one process."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest

import formations
from deploy.live_actions import formation_relations
from deploy.scenario import SCENARIO_DIR
from recording.reader import read_recording

ROOT = Path(__file__).resolve().parents[2]
SMALL = {
    "scenario": {"name": "pair", "duration_s": 3.0, "seed": 4},
    "team": {"count": 2, "start_formation": "line", "start_pose": [0.0, 0.0, 0.0]},
    "arena": {"bounds": [-5.0, -5.0, 5.0, 5.0]},
    "target": {"at": [4.0, 0.0]},
    "phase": [{"at_s": 0, "formation": "column"}],
}


def test_the_package_only_re_exports_and_states_its_versions() -> None:
    tree = ast.parse((ROOT / "formations" / "__init__.py").read_text())
    defined = [n for n in tree.body if isinstance(n, ast.FunctionDef | ast.ClassDef | ast.AsyncFunctionDef)]
    assert defined == []  # the implementation lives in deploy/
    assert formations.API_VERSION.count(".") == 2 and all(p.isdigit() for p in formations.API_VERSION.split("."))
    assert f"API version {formations.API_VERSION}," in (ROOT / "README.md").read_text()  # stated there
    assert f"(`{formations.API_VERSION}` in this release)" in (ROOT / "docs" / "api.md").read_text()
    assert formations.__version__ != "0.0.0"  # installed: the package's own version
    assert set(formations.__all__) <= set(dir(formations))


def test_load_by_name_path_and_dict_validates_as_the_file_does(tmp_path: Path) -> None:
    by_name = formations.load("fig6-line")
    by_path = formations.load(SCENARIO_DIR / "fig6-line.toml")
    assert by_name.robots == by_path.robots and by_name.phases == by_path.phases
    pair = formations.load(SMALL)
    assert pair.name == "pair" and len(pair.robots) == 2 and pair.phases[0].formation == "column"
    with pytest.raises(formations.ScenarioError, match=r"team\.count.*>= 1"):
        formations.load({**SMALL, "team": {**SMALL["team"], "count": 0}})
    with pytest.raises(formations.ScenarioError, match="no scenario file 'fig6-lin'.*did you mean 'fig6-line'"):
        formations.load("fig6-lin")
    assert "fig9-diamond-column" in formations.scenarios()


def test_with_changes_team_formation_phases_faults_and_names_the_keyword_in_errors() -> None:
    base = formations.load("fig9-diamond-column")
    six = base.with_(robots=6, duration_s=12.0, seed=9)
    assert len(six.robots) == 6 and six.ticks == round(12.0 / six.dt) and six.seed == 9
    column = base.with_(
        formation="column", phases=[{"at_s": 0, "formation": "column"}, {"at_s": 5, "formation": "line"}]
    )
    assert [p.formation for p in column.phases] == ["column", "line"] and column.phases[1].at_s == 5
    first = base.with_(formation="column")
    assert first.phases[0].formation == "column" and [p.formation for p in first.phases[1:]] == ["diamond", "column"]
    faulty = base.with_(
        faults=[{"drop": 0.2}], process_faults=[{"robot": 1, "at_s": 3.0, "action": "freeze"}], params={"k_col": 2.0}
    )
    assert faulty.faults[-1].drop == 0.2 and faulty.process_faults[0].action == "freeze"
    assert faulty.params["k_col"] == 2.0
    with pytest.raises(formations.ScenarioError, match=r"with_\(formation=\.\.\.\).*unknown formation 'lin'.*'line'"):
        base.with_(formation="lin")
    with pytest.raises(formations.ScenarioError, match=r"with_\(process_faults=\.\.\.\).*no robot 7"):
        base.with_(process_faults=[{"robot": 7, "at_s": 1.0, "action": "kill"}])
    with pytest.raises(formations.ScenarioError, match=r"with_\(colour=\.\.\.\): unknown change"):
        base.with_(colour="red")
    assert base.with_() == base and base.phases[0].formation == "line"  # the original is unchanged


def test_run_inprocess_gives_the_summary_arrays_and_the_recording(tmp_path: Path) -> None:
    scenario = formations.load(SMALL)
    measured = formations.run(scenario, record=False)
    assert measured.recording is None and measured.complete
    assert measured.poses.shape == (scenario.ticks + 1, 2, 3) and measured.t[-1] == pytest.approx(3.0)
    assert measured.alive.all() and measured.error.shape == (scenario.ticks + 1,)
    assert measured.error[0] > measured.error[-1]  # the pair closes up into its column
    recorded = formations.run(scenario, out=tmp_path / "pair.mcap")
    assert recorded.recording == tmp_path / "pair.mcap" and recorded.summary["out"] == str(tmp_path / "pair.mcap")
    assert np.array_equal(recorded.poses, measured.poses) and np.array_equal(recorded.error, measured.error)
    opened = formations.open(tmp_path / "pair.mcap")
    assert np.array_equal(opened.poses, recorded.poses) and opened.phases[0]["formation"] == "column"
    assert opened.summary["collisions"] == recorded.summary["collisions"] == opened.collisions
    truths = read_recording(tmp_path / "pair.mcap").truths
    assert opened.poses[-1, 1, 0] == next(r.x for r in truths[-1].robots if r.id == 1)
    frame = opened.dataframe()
    assert list(frame.columns) == ["t", "robot", "x", "y", "phi", "alive", "error"]
    assert len(frame) == 2 * (scenario.ticks + 1) and frame["x"].iloc[-1] == opened.poses[-1, 1, 0]
    with pytest.raises(formations.ScenarioError, match="record=False works with mode='inprocess' only"):
        formations.run(scenario, mode="lockstep", record=False)
    with pytest.raises(formations.ScenarioError, match="mode: one of"):
        formations.run(scenario, mode="fast")


def test_open_refuses_what_is_not_a_recording(tmp_path: Path) -> None:
    (tmp_path / "x.mcap").write_text("hello")
    with pytest.raises(formations.RecordingError, match="not an MCAP file"):
        formations.open(tmp_path / "x.mcap")
    with pytest.raises(formations.RecordingError, match="no recording at"):
        formations.open(tmp_path / "none.mcap")


def test_a_live_switch_of_some_robots_renames_the_catalogue_formation() -> None:
    relations = formation_relations("line", [3, 1, 2], 0.1)
    by_robot = {r.robot: r for r in relations}
    assert by_robot[3].leader is None and by_robot[1].leader == 3 and by_robot[2].leader == 1
    with pytest.raises(formations.ScenarioError, match="unknown formation 'lin'"):
        formation_relations("lin", [0, 1], 0.1)
    with pytest.raises(formations.ScenarioError, match="distinct"):
        formation_relations("line", [1, 1], 0.1)


def test_load_raises_the_message_the_cli_prints(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from deploy.cli import main

    bad = tmp_path / "bad.toml"
    bad.write_text((SCENARIO_DIR / "fig6-line.toml").read_text().replace("count = 4", "count = 4\ncolour = 1"))
    with pytest.raises(formations.ScenarioError) as raised:
        formations.load(bad)
    assert main(["run", str(bad), "--mode", "inprocess", "--no-record"]) == 2
    assert capsys.readouterr().err.strip() == f"formations: {raised.value}"
    assert "team.colour: unknown field" in str(raised.value)
