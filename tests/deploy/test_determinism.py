"""Determinism with IR noise on, over every paper scenario: the same seed gives the same run to
the bit, in one process and (lockstep) over many; another seed, or no noise, differs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from deploy.inprocess import run_inprocess
from deploy.runconfig import scenario_params
from deploy.runner import run_scenario
from deploy.scenario import Override, Scenario, load_scenario
from deploy.supervisor import run_distributed
from recording.reader import read_recording
from tests.deploy.test_scenarios import PAPER

NOISE_M = 0.02


def _noisy(name: str, duration_s: float, noise_m: float = NOISE_M, seed: int | None = None) -> Scenario:
    overrides = [Override("sensors.noise_std_m", noise_m, "test"), Override("scenario.duration_s", duration_s, "test")]
    if seed is not None:
        overrides.append(Override("scenario.seed", seed, "test"))
    return load_scenario(name, overrides)


def _poses(scenario: Scenario) -> np.ndarray:
    return run_inprocess(scenario, scenario_params(scenario)).truth.poses()


@pytest.mark.parametrize("name", PAPER)
def test_inprocess_with_ir_noise_is_bit_identical_for_a_seed(name: str) -> None:
    scenario = _noisy(name, 30.0)
    assert scenario.sensors.noise_std_m == NOISE_M
    first, again = _poses(scenario), _poses(scenario)
    assert np.array_equal(first, again)
    assert not np.array_equal(first, _poses(_noisy(name, 30.0, seed=scenario.seed + 1)))
    assert not np.array_equal(first, _poses(_noisy(name, 30.0, noise_m=0.0)))  # the noise is used


@pytest.mark.multiprocess
def test_lockstep_with_ir_noise_is_bit_identical_to_inprocess(tmp_path: Path) -> None:
    scenario = _noisy("fig9-diamond-column", 25.0)
    params = scenario_params(scenario)
    run_scenario(scenario, params, out=tmp_path / "inprocess.mcap")
    distributed = run_distributed(scenario, params, mode="lockstep", out=tmp_path / "lockstep.mcap")
    a, b = read_recording(tmp_path / "inprocess.mcap"), read_recording(tmp_path / "lockstep.mcap")
    assert len(b.truths) == scenario.ticks + 1 and distributed.summary["complete"]
    assert a.truths == b.truths  # every pose and contact of every tick, bit for bit
