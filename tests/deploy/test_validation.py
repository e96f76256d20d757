"""Every bad input of issue 10 is refused before anything runs: exit 2, the file (or option),
the field and a fix, never a traceback; and the overrides are validated with the file."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import pytest

from agents.params import Params
from deploy.cli import main
from deploy.runconfig import run_config, scenario_params
from deploy.scenario import Override, ScenarioError, load_scenario, parse_scenario

GOOD = """
[scenario]
duration_s = 10
seed = 1
[team]
count = 2
radius = 0.1
start = [[0.0, 0.0, 0.0], [-0.7, 0.0, 0.0]]
[arena]
bounds = [-5.0, -5.0, 5.0, 5.0]
circles = [[3.0, 3.0, 0.2]]
[target]
at = [4.0, 0.0]
[sensors]
range_m = 0.8
rays = 5
noise_std_m = 0.0
[params]
k_line = 2.0
[[phase]]
at_s = 0
formation = "column"
d = 0.5
converge_within_s = 5
hold_s = 5
tolerance = 0.1
"""

# (what to replace, with what, the field the message must name)
FILE_CASES = [
    ("radius = 0.1", "radius = nan", "team.radius"),
    ("radius = 0.1", "radius = inf", "team.radius"),
    ("at = [4.0, 0.0]", "at = [nan, 0.0]", "target.at[0]"),
    ("at = [4.0, 0.0]", "at = [4.0, inf]", "target.at[1]"),
    ("[-0.7, 0.0, 0.0]]", "[-0.7, nan, 0.0]]", "team.start[1][1]"),
    ("[[0.0, 0.0, 0.0],", "[[0.0, 0.0, inf],", "team.start[0][2]"),
    ("duration_s = 10", "duration_s = nan", "scenario.duration_s"),
    ("duration_s = 10", "duration_s = inf", "scenario.duration_s"),
    ("duration_s = 10", "duration_s = 1e300", "scenario.duration_s"),
    ("duration_s = 10", "duration_s = -1", "scenario.duration_s"),
    ("[[3.0, 3.0, 0.2]]", "[[3.0, nan, 0.2]]", "arena.circles[0][1]"),
    ("[[3.0, 3.0, 0.2]]", "[[3.0, 3.0, inf]]", "arena.circles[0][2]"),
    ("k_line = 2.0", "k_line = nan", "params.k_line"),
    ("k_line = 2.0", "k_line = inf", "params.k_line"),
    ("k_line = 2.0", "k_line = true", "params.k_line"),
    ("k_line = 2.0", "c1_leader_masking = 1.0", "params.c1_leader_masking"),
    ("seed = 1", "seed = -1", "scenario.seed"),
    ("range_m = 0.8", "range_m = -1", "sensors.range_m"),
    ("rays = 5", "rays = 0", "sensors.rays"),
    ("noise_std_m = 0.0", "noise_std_m = nan", "sensors.noise_std_m"),
    ("rays = 5", "count = 100000000", "sensors.count"),
    ("count = 2", "count = 100000000", "team.count"),
    ("d = 0.5", "d = nan", "phase[0].d"),
    ("tolerance = 0.1", "tolerance = -0.1", "phase[0].tolerance"),
    ("hold_s = 5", "hold_s = -5", "phase[0].hold_s"),
    ("converge_within_s = 5", "converge_within_s = -5", "phase[0].converge_within_s"),
    # geometry
    ("[-0.7, 0.0, 0.0]]", "[-0.1, 0.0, 0.0]]", "team.start"),  # bodies overlap (-0.2 m gap... )
    ("[-0.7, 0.0, 0.0]]", "[3.0, 3.1, 0.0]]", "team.start[1]"),  # inside a circle obstacle
    ("[-0.7, 0.0, 0.0]]", "[-6.0, 0.0, 0.0]]", "team.start[1]"),  # outside the arena
    ("[-0.7, 0.0, 0.0]]", "[-4.95, 0.0, 0.0]]", "team.start[1]"),  # its body through a wall
    ("at = [4.0, 0.0]", "at = [40.0, 0.0]", "target.at"),
    ("duration_s = 10", "duration_s = 10\ndt = 0", "scenario.dt"),
    ("duration_s = 10", "duraton_s = 10", "scenario.duraton_s"),
]


def _file(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    return path


def _refused(args: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    """``formations ARGS`` in this process: exit 2 and the message (a traceback would raise)."""
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.startswith("formations: ") and "Traceback" not in err
    return err


def test_the_base_case_is_good() -> None:
    assert parse_scenario(GOOD).ticks == 200


@pytest.mark.parametrize(("old", "new", "field"), FILE_CASES, ids=[c[1] for c in FILE_CASES])
def test_a_bad_value_in_the_file_is_refused(
    old: str, new: str, field: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert old in GOOD
    path = _file(tmp_path, GOOD.replace(old, new, 1))
    err = _refused(["run", str(path), "--mode", "inprocess", "--no-record", "--quiet"], capsys)
    assert f"{path}: {field}" in err, err


def test_overlapping_starts_name_both_robots_and_the_gap(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match=r"robots 0 and 1 start 0\.100 m apart"):
        parse_scenario(GOOD.replace("[-0.7, 0.0, 0.0]]", "[-0.1, 0.0, 0.0]]"))


def test_a_start_inside_a_box_is_refused() -> None:
    text = GOOD.replace("circles = [[3.0, 3.0, 0.2]]", "boxes = [[-1.0, -0.5, -0.5, 0.5]]")
    with pytest.raises(ScenarioError, match=r"team.start\[1\]: robot 1 .* overlaps obstacle polygon 0"):
        parse_scenario(text)


def test_a_line_chain_with_alternating_sides_puts_two_robots_on_one_place() -> None:
    text = (
        GOOD.replace("count = 2", "count = 3")
        .replace(
            "start = [[0.0, 0.0, 0.0], [-0.7, 0.0, 0.0]]",
            "start = [[0.0, 0.0, 0.0], [-0.7, 0.0, 0.0], [-1.4, 0.0, 0.0]]",
        )
        .replace(
            'formation = "column"',
            'relations = [{robot = 0}, {robot = 1, leader = 0, kind = "line", '
            'side = 1}, {robot = 2, leader = 1, kind = "line", side = -1}]',
        )
    )
    with pytest.raises(ScenarioError, match=r"phase\[0\]: robots 0 and 2 have desired places 0\.000 m apart"):
        parse_scenario(text)
    # the same chain on one side is a proper line
    parse_scenario(text.replace("side = -1", "side = 1"))


def test_negative_start_d_is_refused() -> None:
    text = GOOD.replace("start = [[0.0, 0.0, 0.0], [-0.7, 0.0, 0.0]]", 'start_formation = "column"\nstart_d = -0.5')
    with pytest.raises(ScenarioError, match=r"team.start_d: expected float >= 0.0, got -0.5"):
        parse_scenario(text)


def test_unknown_key_in_a_phase_gets_a_did_you_mean() -> None:
    with pytest.raises(ScenarioError, match=r"phase\[0\].tolerence: unknown field. did you mean 'tolerance'"):
        parse_scenario(GOOD.replace("tolerance = 0.1", "tolerence = 0.1"))


@pytest.mark.parametrize(
    "data",
    [b"\x89PNG\r\n\x1a\n\x00\x00\xff\xfe", "name = 'caf\xe9'".encode("latin-1"), b"[scenario]\nduration_s = 1\x00\n"],
    ids=["binary", "latin-1", "nul"],
)
def test_a_binary_or_non_utf8_file_is_refused(data: bytes, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "bad.toml"
    path.write_bytes(data)
    err = _refused(["run", str(path), "--mode", "inprocess", "--no-record", "--quiet"], capsys)
    assert str(path) in err


def test_a_huge_file_is_refused_unread(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "huge.toml"
    path.write_text(GOOD + "# " + "x" * 1_100_000 + "\n")
    assert "larger than 1,000,000 bytes" in _refused(["run", str(path), "--quiet"], capsys)


OPTION_CASES = [
    (["--set", "q_heading=nan"], "--set q_heading", "params.q_heading"),
    (["--set", "v_max=-1"], "--set v_max", "params.v_max"),
    (["--set", "dt=0"], "--set dt", "scenario.dt"),
    (["--set", "dt=nan"], "--set dt", "scenario.dt"),
    (["--set", "k_line=true"], "--set k_line", "params.k_line"),
    (["--set", "c6_yielding=1"], "--set c6_yielding", "params.c6_yielding"),
    (["--set", "k_coll=2"], "--set k_coll", "did you mean 'k_col'"),
    (["--duration", "0"], "--duration", "scenario.duration_s"),
    (["--duration", "-5"], "--duration", "scenario.duration_s"),
    (["--duration", "nan"], "--duration", "scenario.duration_s"),
    (["--duration", "1e300"], "--duration", "scenario.duration_s"),
    (["--seed", "-1"], "--seed", "scenario.seed"),
    (["--drop", "1.5"], "link-fault options", "fault[0].drop"),
    (["--jitter", "nan"], "link-fault options", "fault[0].jitter"),
    (["--drop", "0.1", "--fault-window", "5,1"], "link-fault options", "fault[0]"),
    (["--fault-window", "1,5"], "--fault-window", "no link fault"),
    (["--out", "/proc/version"], "--out /proc/version", "cannot write there"),
    (["--connect", "garbage"], "--connect 'garbage'", "tcp/127.0.0.1:7447"),
    (["--connect", "tcp/127.0.0.1:99999"], "--connect", "Zenoh endpoint"),
    (["--speed", "nan"], "--speed", "(0, 1000]"),
]


@pytest.mark.parametrize(("options", "origin", "field"), OPTION_CASES, ids=[" ".join(c[0]) for c in OPTION_CASES])
def test_a_bad_option_is_refused_naming_it(
    options: list[str], origin: str, field: str, capsys: pytest.CaptureFixture[str]
) -> None:
    err = _refused(["run", "fig9-diamond-column", "--mode", "inprocess", "--quiet", *options], capsys)
    assert origin in err and field in err, err


def test_out_a_folder_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert "not a regular file" in _refused(["run", "--out", str(tmp_path), "--quiet"], capsys)


@pytest.mark.parametrize(
    ("options", "field"),
    [
        (["--seeds", "0"], "--seeds"),
        (["--jobs", "0"], "--jobs"),
        (["--drop", "0,2"], "fault[0].drop"),
        (["--latency", "nan"], "fault[0].latency"),
    ],
)
def test_sweep_options_are_validated(
    options: list[str], field: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    err = _refused(["sweep", "fig9-diamond-column", "--out", str(tmp_path / "s"), "--quiet", *options], capsys)
    assert field in err
    assert not (tmp_path / "s").exists(), "nothing runs, nothing is written"


def test_sweep_into_a_folder_of_another_sweep_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "fig9-diamond-column-lat0-drop0-seed1-raw.mcap").write_bytes(b"a recording")
    err = _refused(["sweep", "fig9-diamond-column", "--out", str(tmp_path), "--quiet"], capsys)
    assert "another sweep" in err and "new folder" in err
    assert (tmp_path / "fig9-diamond-column-lat0-drop0-seed1-raw.mcap").read_bytes() == b"a recording"


def test_a_shorter_duration_drops_the_phases_after_it() -> None:
    scenario = load_scenario("fig9-diamond-column", [Override("scenario.duration_s", 25.0, "--duration")])
    assert scenario.ticks == 500 and [p.at_s for p in scenario.phases] == [0.0, 20.0]


def test_set_dt_is_one_value_everywhere() -> None:
    scenario = load_scenario("fig9-diamond-column", [Override("scenario.dt", 0.1, "--set dt")])
    params = scenario_params(scenario)
    config = run_config(scenario, "r", params)
    assert scenario.dt == params.dt == config.dt == 0.1
    assert scenario.ticks == 1100 and scenario.tick_of(20.0) == 200
    assert params.beta_1 == pytest.approx(1 / (3.5 * 0.1))
    assert Params().beta_1 == pytest.approx(1 / (3.5 * 0.05))
    assert Params(beta1=3.0).beta_1 == 3.0  # set explicitly, it is what it says
    with pytest.raises(ValueError, match="dt"):
        run_config(scenario, "r", Params(dt=0.05))  # a second dt is refused, not used


def test_set_dt_runs_with_that_dt(capsys: pytest.CaptureFixture[str]) -> None:
    import json

    assert (
        main(["run", "--mode", "inprocess", "--no-record", "--quiet", "--json", "--duration", "3", "--set", "dt=0.1"])
        == 0
    )
    summary = json.loads(capsys.readouterr().out)
    assert summary["ticks"] == 30 and summary["sim_s"] == pytest.approx(3.0) and summary["complete"]


def test_a_subprocess_shows_no_traceback(tmp_path: Path) -> None:
    path = tmp_path / "bad.toml"
    path.write_bytes(b"\xff\xfe\x00garbage")
    done = subprocess.run(
        [sys.executable, "-m", "deploy.cli", "run", str(path)], capture_output=True, text=True, timeout=60
    )
    assert done.returncode == 2 and "Traceback" not in done.stderr and "not UTF-8" in done.stderr


def test_params_refuse_every_non_finite_number() -> None:
    for name in ("k_line", "v_min", "q_heading", "beta1", "omega_max"):
        with pytest.raises(ValueError, match=name):
            Params(**{name: math.inf})  # type: ignore[arg-type]
