"""The atlas (docs/atlas.md): generated cases, their geometric deadlines, and a small fixed atlas."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from agents.formations import CATALOGUE
from deploy.atlas import FAMILIES, Outcome, deadline_s, make_atlas, make_case, run_case, write_results
from deploy.cli import main
from deploy.scenario import parse_scenario

# the CI atlas: three cases per family, teams of 3-6, obstacles covering 1 % of the field
CI_ATLAS = make_atlas(FAMILIES, 3, atlas_seed=1, density=0.01, max_team=6)
KNOWN_FAILURES: dict[str, str] = {}
"""Cases of the CI atlas known to fail, by name, with the reason: each is a strict xfail."""


def test_a_case_is_drawn_from_its_seed_alone() -> None:
    assert make_case("free", 7, 3).text == make_case("free", 7, 3).text
    assert make_case("free", 7, 3).text != make_case("free", 8, 3).text
    assert make_case("free", 7, 3).text != make_case("free", 7, 4).text


@pytest.mark.parametrize("family", FAMILIES)
def test_generated_cases_are_valid_scenarios_without_overlap(family: str) -> None:
    for index in range(20):
        case = make_case(family, index, 5)
        scenario = parse_scenario(case.text)
        assert 3 <= len(scenario.robots) <= 16
        assert 0.3 <= case.d <= 1.0
        xy = np.array([(r.x, r.y) for r in scenario.robots])
        gaps = np.hypot(*(xy[:, None] - xy[None, :]).transpose(2, 0, 1)) + np.eye(len(xy)) * 9
        assert gaps.min() >= 0.2, case.name  # no two bodies overlap
        xmin, ymin, xmax, ymax = scenario.world.bounds
        assert xy[:, 0].min() > xmin + 1 and xy[:, 0].max() < xmax - 1, case.name  # clear of walls
        assert xy[:, 1].min() > ymin + 1 and xy[:, 1].max() < ymax - 1, case.name
        for x, y, r in scenario.world.circles:
            assert np.hypot(xy[:, 0] - x, xy[:, 1] - y).min() > r + 0.1, case.name
        assert scenario.duration_s >= scenario.phases[-1].at_s + case.deadline_s


def test_every_formation_and_team_size_appears() -> None:
    cases = [make_case(f, i, 1) for f in FAMILIES for i in range(60)]
    shapes = {c.formation.split(" ")[0] for c in cases}
    assert set(CATALOGUE) <= shapes
    assert {c.team for c in cases} == set(range(3, 17))
    assert sum(c.obstacles > 0 for c in cases if c.family == "obstacles") == 60


def test_the_obstacle_band_ends_field_metres_past_the_box_and_its_crossing_is_in_the_deadline() -> None:
    from deploy.atlas import FIELD_M, _places, crossing_s

    for index in range(10):
        case = make_case("obstacles", index, 2)
        scenario = parse_scenario(case.text)
        circles = np.array(scenario.world.circles)
        assert circles[:, 0].max() <= 2.0 + FIELD_M  # the box is 4 m: nothing past the band
        assert circles[:, 0].max() > 2.0 + FIELD_M - 2.0, case.name  # and the band reaches its end
        lead = scenario.robots[0]
        places = _places(CATALOGUE[case.formation](case.team, case.d, 0.1), lead.x, lead.y, 0.0)
        crossing = crossing_s(lead.x, places, 2.0 + FIELD_M)
        # the formation's tail crosses at cruise speed, then forms as from anywhere (docs/atlas.md)
        assert crossing > FIELD_M / 0.2
        offsets = np.hypot(*(places - np.array([(r.x, r.y) for r in scenario.robots])).T)[1:]
        formed = deadline_s(list(offsets), CATALOGUE[case.formation](case.team, case.d, 0.1))
        assert math.isclose(case.deadline_s, round(formed + crossing, 1), abs_tol=0.11), case.name


def test_deadline_grows_with_the_distance_to_the_places_and_the_tree() -> None:
    column = CATALOGUE["column"](4, 0.5, 0.1)
    # 20 s + 1.5 x 2 m / (0.3 - 0.2) m/s + 2 s x 3 levels
    assert math.isclose(deadline_s([0.5, 2.0, 1.0], column), 20 + 30 + 6)
    diamond = CATALOGUE["diamond"](4, 0.5, 0.1)
    assert math.isclose(deadline_s([2.0], diamond), 20 + 30 + 2)


@pytest.mark.parametrize("case", CI_ATLAS, ids=[c.name for c in CI_ATLAS])
def test_ci_atlas_converges_on_time_without_contact(case: object, request: pytest.FixtureRequest) -> None:
    from deploy.atlas import Case

    assert isinstance(case, Case)
    if case.name in KNOWN_FAILURES:
        request.applymarker(pytest.mark.xfail(reason=KNOWN_FAILURES[case.name], strict=True))
    outcome = run_case(case, "corrected")
    assert outcome.collisions == 0, outcome
    assert outcome.converged, outcome


def _outcome(family: str, variant: str, converged: bool, d: float, team: int) -> Outcome:
    return Outcome(
        family,
        f"atlas-{family}-000",
        1,
        variant,
        "line",
        team,
        d,
        0,
        30.0,
        converged,
        12.0 if converged else math.nan,
        0.02,
        0,
        0.3,
        1.0,
    )


def test_results_table_and_csv(tmp_path: Path) -> None:
    case = make_case("free", 0, 1)
    outcomes = [_outcome("free", "corrected", True, 0.4, 3), _outcome("free", "literal", False, 0.4, 3)]
    outcomes = [Outcome(**{**o.__dict__, "case": case.name}) for o in outcomes]
    paths = write_results([case], outcomes, tmp_path, "header", pictures=False)
    table = (tmp_path / "atlas.md").read_text()
    assert "| free | corrected | 1 | 100.0% | 12.0 | 12.0 |" in table
    assert "| free | literal | 1 | 0.0% | - | - |" in table
    assert (tmp_path / "atlas.csv").read_text().count("\n") == 3
    assert not (tmp_path / "failing").exists()  # only a failing corrected case is written out
    assert [p.name for p in paths] == ["atlas.csv", "atlas.md"]
    assert main(["atlas", "--table", str(tmp_path / "atlas.csv")]) == 0  # re-read
    (tmp_path / "other.csv").write_text("a,b\n1,2\n")
    assert main(["atlas", "--table", str(tmp_path / "other.csv")]) == 2


def test_cli_refuses_an_unknown_family(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["atlas", "--families", "free,forest"]) == 2
    assert "unknown family 'forest'" in capsys.readouterr().err


def test_cli_refuses_an_empty_obstacle_band(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["atlas", "--families", "obstacles", "--field", "0"]) == 2
    assert "--field 0 must be a length above 0 m" in capsys.readouterr().err
