"""A stopped world kills nobody: once resumed, it marks no robot dead and the run is the same.

The world is SIGSTOPped (by PID) for longer than the 1 s liveliness lease in the middle of a
lockstep run and resumed.  Its own session may then expire the robots' leases and see their
tokens vanish until the links are made again; a death is acted on only once confirmed
(world/process.py DEATH_GRACE_S), so every truth is bit for bit the in-process run's and no
robot is ever marked dead.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest

from deploy.runconfig import scenario_params
from deploy.runner import run_scenario
from deploy.scenario import load_scenario
from recording.reader import read_recording
from tests.deploy.freezing import Freezer, run_frozen

pytestmark = pytest.mark.multiprocess

STOP_AT_TICK = 100
STOPPED_S = 4.0
"""Longer than the 1 s lease of the run's processes, which the robots' tokens outlive only
in the world's view."""


def test_a_stopped_world_marks_no_robot_dead_and_changes_no_truth(tmp_path: Path) -> None:
    scenario = replace(load_scenario("fig6-line"), duration_s=20.0)
    out = tmp_path / "lockstep.mcap"
    freezer = Freezer("world", STOP_AT_TICK, STOPPED_S)
    run_frozen(scenario, out, freezer)
    assert STOP_AT_TICK <= freezer.stopped_at_tick < scenario.ticks, freezer.stopped_at_tick
    recorded = read_recording(out)
    assert [t.tick for t in recorded.truths] == list(range(scenario.ticks + 1))
    dead = [(t.tick, r.id) for t in recorded.truths for r in t.robots if not r.alive]
    assert not dead, f"robots marked dead (tick, robot): {dead[:8]}"
    run_scenario(scenario, scenario_params(scenario), out=tmp_path / "inprocess.mcap")
    assert read_recording(tmp_path / "inprocess.mcap").truths == recorded.truths
