"""Every paper scenario, in-process: each phase converges on time, with no contact."""

from __future__ import annotations

import numpy as np
import pytest

from deploy.scenario import paper_scenarios
from tests.conftest import run_case

PAPER = [
    "fig6-line",
    "fig8-square-column",
    "fig9-diamond-column",
    "fig10-column-clutter",
    "fig11-star-a",
    "fig11-star-b",
    "fig12-hexagon",
]


def test_every_paper_figure_has_a_scenario() -> None:
    assert set(PAPER) <= set(paper_scenarios())


@pytest.mark.parametrize("name", PAPER)
def test_paper_scenario_converges_on_time_without_contact(name: str) -> None:
    run = run_case(name)
    assert run.summary["collisions"] == 0
    assert run.summary["min_separation_m"] > 0.0
    assert run.summary["complete"] and run.summary["converged"], run.summary
    for k, phase in enumerate(run.summary["phases"]):
        if not phase["counts"]:  # a phase the scenario marks `judged = false` (fig6's corridors)
            assert run.scenario.phases[k].judged is False
            continue
        assert phase["final_within_tolerance"] and phase["command_applied"], phase
        assert phase["converged"], f"{name} phase {k} ({phase['formation']}) never converged: {phase}"
        assert phase["on_time"], (
            f"{name} phase {k} ({phase['formation']}) settled after {phase['settling_s']} s, "
            f"deadline {phase['deadline_s']} s"
        )


def test_same_seed_same_trajectory_other_seed_differs() -> None:
    first = run_case("fig9-diamond-column", duration_s=30)
    again = run_case("fig9-diamond-column", duration_s=30)
    other = run_case("fig9-diamond-column", duration_s=30, seed=2)
    assert np.array_equal(first.poses, again.poses)
    assert not np.array_equal(first.poses, other.poses)
    # the noise is what differs: same start, different paths within a second
    assert np.array_equal(first.poses[0], other.poses[0])
    assert np.abs(first.poses[20] - other.poses[20]).max() > 1e-6


def test_fig11_architectures_end_in_the_same_geometric_star() -> None:
    from recording.metrics import shape_error

    star_a = run_case("fig11-star-a").poses[-1, :, :2]
    star_b = run_case("fig11-star-b").poses[-1, :, :2]
    assert shape_error(star_a, star_b) < 0.05
    # and that measure can tell shapes apart: a diamond is not this star
    diamond = run_case("fig9-diamond-column", duration_s=55).poses[-1, :, :2]
    assert shape_error(star_a, diamond) > 0.1
