"""A starved recorder loses nothing: a lockstep world keeps within a window of its progress.

The recorder is SIGSTOPped (by PID) for longer than the liveliness lease in the middle of a
lockstep run and resumed: every tick's truth must still be in the file, bit for bit the
in-process run's, and while it was stopped the world ran at most ``RECORDER_WINDOW`` ticks
past the last truth it had written.  Once resumed, the recorder's own session may expire
the others' 1 s leases and make its links again: the truths in flight then come from the
world's cache (zenoh-ext's recovery, world/process.py TRUTH_CACHE).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import msgspec
import pytest

from deploy.runconfig import scenario_params
from deploy.runner import run_scenario
from deploy.scenario import load_scenario
from recording.reader import RecordedMessage, iter_messages, read_recording
from tests.deploy.freezing import Freezer, run_frozen
from world.process import RECORDER_WINDOW

pytestmark = pytest.mark.multiprocess

STOP_AT_TICK = 100
STOPPED_S = 4.0
"""Longer than the 1 s lease of the run's processes, which a silent recorder outlived."""


def _written(path: Path) -> list[tuple[int, int]]:
    """(tick, wall clock of its writing) of every recorded truth."""
    decoder = msgspec.json.Decoder()
    return [
        (record["tick"], record["wall_ns"])
        for m in iter_messages(path)
        if isinstance(m, RecordedMessage) and m.topic == "/world/truth"
        for record in [decoder.decode(m.data)]
    ]


def test_a_stopped_recorder_holds_the_world_back_and_loses_no_truth(tmp_path: Path) -> None:
    scenario = replace(load_scenario("fig6-line"), duration_s=60.0)
    out = tmp_path / "lockstep.mcap"
    freezer = Freezer("recorder", STOP_AT_TICK, STOPPED_S)
    run_frozen(scenario, out, freezer)
    assert freezer.stopped_ns, "the recorder was never stopped"
    written = _written(out)
    assert [tick for tick, _ in written] == list(range(scenario.ticks + 1))
    recorded_before_stop = max(tick for tick, wall_ns in written if wall_ns < freezer.stopped_ns)
    # stopped, the recorder held the world back: it went at most a window past its progress
    assert freezer.tick_at_resume <= recorded_before_stop + RECORDER_WINDOW, (
        recorded_before_stop,
        freezer.tick_at_resume,
    )
    assert freezer.tick_at_resume < scenario.ticks
    run_scenario(scenario, scenario_params(scenario), out=tmp_path / "inprocess.mcap")
    assert read_recording(tmp_path / "inprocess.mcap").truths == read_recording(out).truths
