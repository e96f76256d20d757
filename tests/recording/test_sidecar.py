"""The recorder process of an in-process run (recording/sidecar.py): the file it writes is the
in-thread Recorder's, message for message; its failures are RecordingErrors that name the file."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import time
from pathlib import Path

import pytest

from deploy.inprocess import run_inprocess
from deploy.runconfig import run_config, scenario_params
from deploy.runner import run_metadata
from deploy.scenario import load_scenario
from protocol.bus import InProcessBus
from protocol.keys import Keys
from protocol.messages import RunConfig
from recording.reader import RecordedMessage, RecordingError, iter_messages
from recording.recorder import Recorder
from recording.recorder_options import RecorderOptions
from recording.sidecar import CHILD_NICE, RecorderProcess

START_NS = 1_700_000_000_000_000_000


def _traffic(seconds: float) -> tuple[Keys, RunConfig, list[tuple[str, bytes]]]:
    """What the recorder of a short fig9 run receives, in order."""
    scenario = dataclasses.replace(load_scenario("fig9-diamond-column"), duration_s=seconds)
    params = scenario_params(scenario)
    keys = Keys("sidecar")
    config = run_config(scenario, keys.run, params, run_metadata(scenario, "inprocess", False))
    received: list[tuple[str, bytes]] = []

    def attach(bus: InProcessBus, run_keys: Keys) -> None:
        for key_expr in run_keys.recorded():
            bus.subscribe(key_expr, lambda key, payload: received.append((key, payload)))

    run_inprocess(scenario, params, run=keys.run, attach=attach, config=config)
    return keys, config, received


def _content(path: Path) -> list[tuple[str, int, object]]:
    """(topic, log time, data) of every message, the truth's wall clock left out."""
    out: list[tuple[str, int, object]] = []
    for item in iter_messages(path):
        if isinstance(item, RecordedMessage):
            data: object = item.data
            if item.topic == "/world/truth":
                record = json.loads(item.data)
                assert record.pop("wall_ns") > 0
                data = record
            out.append((item.topic, item.log_time, data))
    return out


def test_the_recorder_process_writes_what_the_in_thread_recorder_writes(tmp_path: Path) -> None:
    keys, config, received = _traffic(12.0)
    files = {}
    for name in ("thread", "process"):
        path = tmp_path / f"{name}.mcap"
        recorder = (Recorder if name == "thread" else RecorderProcess)(
            path, keys, config, RecorderOptions(start_ns=START_NS)
        )
        for key, payload in received:
            recorder.on_message(key, payload)
        recorder.close()
        files[name] = _content(path)
    assert len(files["process"]) > 12 * 20 * 5, len(files["process"])
    assert files["process"] == files["thread"]
    truths = [data for topic, _, data in files["process"] if topic == "/world/truth"]
    assert [t["tick"] for t in truths if isinstance(t, dict)] == list(range(241))


def test_a_claimed_file_that_is_not_empty_is_a_recording_error(tmp_path: Path) -> None:
    keys, config, _ = _traffic(0.1)
    path = tmp_path / "taken.mcap"
    path.write_bytes(b"something")
    with pytest.raises(RecordingError, match=f"{path} is not empty"):
        RecorderProcess(path, keys, config, RecorderOptions(claimed=True))
    assert path.read_bytes() == b"something"


def test_a_recorder_process_that_dies_is_a_recording_error(tmp_path: Path) -> None:
    keys, config, received = _traffic(2.0)
    path = tmp_path / "dead.mcap"
    recorder = RecorderProcess(path, keys, config)
    os.kill(recorder.process.pid, signal.SIGKILL)
    recorder.process.wait(timeout=30)
    with pytest.raises(RecordingError, match=f"the recorder process of {path} exited with status -9"):
        for key, payload in received * 50:  # more than the pipe holds
            recorder.on_message(key, payload)
    recorder.close()  # the error was reported once: closing is quiet


def test_the_recorder_process_runs_below_the_runs_priority(tmp_path: Path) -> None:
    """The child is CHILD_NICE below the run (the run's loop goes first on a busy machine), or
    at the run's own priority with nice=0."""
    keys, config, _ = _traffic(0.1)
    for nice in (CHILD_NICE, 0):
        recorder = RecorderProcess(tmp_path / f"nice-{nice}.mcap", keys, config, nice=nice)
        try:
            deadline = time.monotonic() + 30
            while os.getpriority(os.PRIO_PROCESS, recorder.process.pid) != min(19, os.nice(0) + nice):  # 19: the floor
                assert time.monotonic() < deadline, "the child never lowered its priority"
                time.sleep(0.01)
        finally:
            recorder.close()
