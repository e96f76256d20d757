"""A starved recorder loses nothing: a lockstep world keeps within a window of its progress.

The recorder is SIGSTOPped (by PID) for longer than the liveliness lease in the middle of a
lockstep run and resumed: every tick's truth must still be in the file, bit for bit the
in-process run's, and while it was stopped the world ran at most ``RECORDER_WINDOW`` ticks
past the last truth it had written.  Once resumed, the recorder's own session may expire
the others' 1 s leases and make its links again: the truths in flight then come from the
world's cache (zenoh-ext's recovery, world/process.py TRUTH_CACHE).
"""

from __future__ import annotations

import os
import re
import signal
import threading
import time
from dataclasses import replace
from pathlib import Path

import msgspec
import pytest

from deploy.runconfig import scenario_params
from deploy.runner import run_scenario
from deploy.scenario import load_scenario
from deploy.supervisor import Supervisor
from recording.reader import RecordedMessage, iter_messages, read_recording
from world.process import RECORDER_WINDOW

pytestmark = pytest.mark.multiprocess

STOP_AT_TICK = 100
STOPPED_S = 4.0
"""Longer than the 1 s lease of the run's processes, which a silent recorder outlived."""


class RecorderFreezer:
    """SIGSTOP the run's recorder once the world passes STOP_AT_TICK, SIGCONT it STOPPED_S
    later; the wall clock of the stop and the world's tick just before the resume."""

    def __init__(self) -> None:
        self.pid: int | None = None
        self.supervisor: Supervisor | None = None
        self.stopped_ns = 0
        self.tick_at_resume = -1
        self.thread = threading.Thread(target=self._freeze, daemon=True)

    def announce(self, text: str) -> None:
        match = re.search(r"started recorder \(pid (\d+)\)", text)
        if match:
            self.pid = int(match.group(1))

    def progress(self, tick: int, total: int) -> None:
        if not self.thread.is_alive() and not self.stopped_ns:
            self.thread.start()

    def _freeze(self) -> None:
        assert self.pid is not None and self.supervisor is not None
        while self.supervisor.tick < STOP_AT_TICK:
            time.sleep(0.001)
        os.kill(self.pid, signal.SIGSTOP)
        try:
            self.stopped_ns = time.time_ns()
            time.sleep(STOPPED_S)
            self.tick_at_resume = self.supervisor.tick  # the world's, as its tick messages say
        finally:
            os.kill(self.pid, signal.SIGCONT)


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
    params = scenario_params(scenario)
    out = tmp_path / "lockstep.mcap"
    out.touch()
    freezer = RecorderFreezer()
    supervisor = Supervisor(scenario, params, "lockstep", out, announce=freezer.announce)
    freezer.supervisor = supervisor
    try:
        supervisor.start()
        supervisor.wait(freezer.progress)
    finally:
        supervisor.stop()
        freezer.thread.join()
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
    run_scenario(scenario, params, out=tmp_path / "inprocess.mcap")
    assert read_recording(tmp_path / "inprocess.mcap").truths == read_recording(out).truths
