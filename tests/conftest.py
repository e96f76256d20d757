"""Shared test helpers: run a scenario in-process and collect what observers see."""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import settings

from deploy.inprocess import run_inprocess
from deploy.runconfig import phase_specs, scenario_params
from deploy.scenario import Scenario, load_scenario
from deploy.summary import summarize
from protocol.bus import InProcessBus
from protocol.codec import decode
from protocol.keys import Keys
from protocol.messages import Diag

settings.register_profile("ci", derandomize=True, max_examples=200, deadline=None)
settings.load_profile("ci")

CASES = Path(__file__).parent / "cases"


@dataclass
class CaseRun:
    scenario: Scenario
    summary: dict[str, Any]
    poses: np.ndarray
    diags: list[Diag]

    def phase(self, k: int = 0) -> dict[str, Any]:
        phase: dict[str, Any] = self.summary["phases"][k]
        return phase


def run_case(
    name: str,
    paper_literal: bool = False,
    seed: int | None = None,
    duration_s: float | None = None,
    **overrides: float | bool,
) -> CaseRun:
    """Run a scenario (a name in scenarios/ or a file in tests/cases) in-process."""
    path = CASES / f"{name}.toml"
    scenario = load_scenario(str(path) if path.is_file() else name)
    if seed is not None:
        scenario = replace(scenario, seed=seed)
    if duration_s is not None:
        scenario = replace(scenario, duration_s=duration_s)
    params = scenario_params(scenario, paper_literal, dict(overrides))
    diags: list[Diag] = []

    def attach(bus: InProcessBus, keys: Keys) -> None:
        bus.subscribe(keys.diag(0).replace("/0/", "/*/"), lambda key, payload: diags.append(decode(payload, Diag)))

    output = run_inprocess(scenario, params, attach=attach)
    summary = summarize(
        output.truth.poses(),
        output.truth.contacts(),
        phase_specs(scenario),
        [r.radius for r in scenario.robots],
        scenario.dt,
        scenario=scenario.name,
        mode="inprocess",
        seed=scenario.seed,
        wall_s=output.wall_s,
    )
    return CaseRun(scenario, summary, output.truth.poses(), diags)


@pytest.fixture
def case() -> Any:
    return run_case
