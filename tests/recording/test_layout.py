"""The layout sized to a team: every robot has its series in every plot, in its body's colour."""

from __future__ import annotations

import pytest

from recording.layout import LAYOUT, layout, layout_text, robot_hex


def test_the_shipped_file_is_the_default_layout() -> None:
    assert layout_text() == LAYOUT.read_text()


@pytest.mark.parametrize("robots", [1, 6, 16])
def test_each_plot_has_one_series_per_robot(robots: int) -> None:
    plots = {k: v for k, v in layout(robots)["configById"].items() if k.startswith("Plot!")}
    assert set(plots) == {"Plot!heading", "Plot!speed", "Plot!desired"}
    for panel in plots.values():
        assert [p["label"] for p in panel["paths"]] == [f"robot {i}" for i in range(robots)]
        assert [p["color"] for p in panel["paths"]] == [robot_hex(i) for i in range(robots)]
    assert plots["Plot!heading"]["paths"][-1]["value"] == f"/world/truth.robots[:]{{id=={robots - 1}}}.phi"
    assert plots["Plot!desired"]["paths"][-1]["value"] == f"/robot/{robots - 1}/diag.v_d"


def test_the_other_panels_are_the_shipped_ones() -> None:
    shipped, sized = layout(), layout(9)
    assert sized["layout"] == shipped["layout"]
    for key, panel in shipped["configById"].items():
        if not key.startswith("Plot!"):
            assert sized["configById"][key] == panel


@pytest.mark.parametrize("robots", [0, 1025])
def test_a_team_size_out_of_range_is_refused(robots: int) -> None:
    with pytest.raises(ValueError, match="robots must be 1..1024"):
        layout(robots)
