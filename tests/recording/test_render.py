"""``formations render``: the three pictures of a short recorded run, and the Foxglove layout."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from matplotlib.image import imread

from deploy.runconfig import scenario_params
from deploy.runner import run_scenario
from deploy.scenario import load_scenario
from recording import render as render_module
from recording.reader import Recording, read_recording
from recording.render import heading_figure, moments, read_streams, render, run_phases, snapshot_figure

LAYOUT = Path(__file__).parents[2] / "recording" / "layouts" / "formations-layout.json"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> Path:
    scenario = dataclasses.replace(load_scenario("fig9-diamond-column"), duration_s=30)
    path = tmp_path_factory.mktemp("render") / "fig9.mcap"
    run_scenario(scenario, scenario_params(scenario), out=path)
    return path


@pytest.fixture(scope="module")
def recording(recorded: Path) -> Recording:
    return read_recording(recorded)


def test_render_writes_three_paper_style_pngs(recorded: Path, tmp_path: Path) -> None:
    written = render(recorded, tmp_path / "out")
    assert [p.name for p in written] == ["snapshots.png", "heading-dynamics.png", "formation-error.png"]
    for path in written:
        data = path.read_bytes()
        assert data[:8] == PNG_MAGIC, path
        assert len(data) > 20_000, path
        rgb = (imread(path)[..., :3] * 255).astype(np.uint32)
        colours = np.unique((rgb[..., 0] << 16) | (rgb[..., 1] << 8) | rgb[..., 2])
        assert len(colours) > 50, (path, len(colours))


def test_snapshots_have_four_lettered_panels(recording: Recording) -> None:
    times = moments(recording, run_phases(recording))
    assert len(times) == 4 and times[0] == 0.0 and times[-1] == pytest.approx(recording.truths[-1].t)
    assert times == sorted(times)
    figure = snapshot_figure(recording, times)
    assert len(figure.axes) == 4
    assert [ax.get_title(loc="left") for ax in figure.axes] == ["A", "B", "C", "D"]
    for ax, t in zip(figure.axes, times, strict=True):
        assert ax.get_title().startswith(f"t = {t:.1f} s")
        assert ax.get_aspect() == 1.0
        x0, x1 = ax.get_xlim()
        bounds = recording.config.world.bounds
        assert x1 - x0 < bounds[2] - bounds[0]  # zoomed on the team, not the whole arena


def test_heading_dynamics_has_a_row_per_robot(recording: Recording) -> None:
    diags = read_streams(recording).diags
    robots = [r.id for r in recording.config.robots]
    assert sorted(diags) == sorted(robots)
    times = moments(recording, run_phases(recording))[1:]
    figure = heading_figure(diags, times)
    assert len(figure.axes) == len(robots) * len(times)
    spec = figure.axes[0].get_subplotspec()
    assert spec is not None
    rows, cols = spec.get_geometry()[:2]
    assert (rows, cols) == (len(robots), 3)
    for ax in figure.axes:
        assert len(ax.get_lines()) >= 5  # obstacles, formation, total, zero line, current heading
    assert figure.axes[-1].get_xlabel() == "heading φ (rad)"
    assert figure.axes[0].get_ylabel() == "dφ/dt (rad/s)"


def test_without_diags_the_heading_plot_is_skipped(
    recorded: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    real = render_module.read_streams
    monkeypatch.setattr(render_module, "read_streams", lambda r: dataclasses.replace(real(r), diags={}))
    written = render(recorded, tmp_path)
    assert [p.name for p in written] == ["snapshots.png", "formation-error.png"]
    assert not (tmp_path / "heading-dynamics.png").exists()
    assert "heading-dynamics.png not written" in capsys.readouterr().err


def _leaves(node: object) -> list[str]:
    if isinstance(node, str):
        return [node]
    assert isinstance(node, dict)
    return _leaves(node["first"]) + _leaves(node["second"])


def test_foxglove_layout_is_valid_and_shows_the_run() -> None:
    text = LAYOUT.read_text()
    layout = json.loads(text)
    assert {"configById", "globalVariables", "userNodes", "playbackConfig", "layout"} <= set(layout)
    panels = layout["configById"]
    assert sorted(_leaves(layout["layout"])) == sorted(panels)
    assert {p.split("!")[0] for p in panels} == {"3D", "Plot", "RosOut", "RawMessages"}
    three_d = {k: v for k, v in panels.items() if k.startswith("3D!")}
    # one camera on the team leader (robots readable), one on the arena's centre
    assert {v["followTf"] for v in three_d.values()} == {"team_leader", "arena"}
    for view in three_d.values():
        assert {"/scene", "/scene/arena", "/tf"} <= set(view["topics"])
        assert view["scene"]["transforms"]["showLabel"] is False  # frame labels hide the bodies
    assert next(v for k, v in panels.items() if k.startswith("RosOut!"))["topicToRender"] == "/events"
    assert next(v for k, v in panels.items() if k.startswith("RawMessages!"))["topicPath"] == "/world/truth"
    plots = {k: v for k, v in panels.items() if k.startswith("Plot!")}
    plotted = {p["value"] for v in plots.values() for p in v["paths"]}
    assert {f"/world/truth.robots[:]{{id=={i}}}.phi" for i in range(4)} <= plotted
    assert {f"/world/truth.robots[:]{{id=={i}}}.v" for i in range(4)} <= plotted
    assert {f"/robot/{i}/diag.v_d" for i in range(4)} <= plotted
    for plot in plots.values():  # legends beside the plot, not over it
        assert plot["legendDisplay"] == "left" and plot["showLegend"]
