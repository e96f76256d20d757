"""Recording paths: created exclusively, a default name that is taken gets a suffix (issue 10.5)."""

from __future__ import annotations

import dataclasses
import threading
from datetime import datetime
from pathlib import Path

import pytest

from deploy import runner
from deploy.cli import main
from deploy.runconfig import scenario_params
from deploy.runner import RunResult, run_scenario
from deploy.scenario import load_scenario
from recording.paths import claim
from recording.reader import RecordingError, read_recording

SCENARIO = "fig9-diamond-column"


def test_claim_creates_the_file_empty_and_suffixes_a_taken_default(tmp_path: Path) -> None:
    name = tmp_path / "runs" / "fig9-20261215-101010.mcap"
    assert claim(name, suffix_if_taken=True) == name and name.stat().st_size == 0
    assert claim(name, suffix_if_taken=True) == tmp_path / "runs" / "fig9-20261215-101010-2.mcap"
    assert claim(name, suffix_if_taken=True) == tmp_path / "runs" / "fig9-20261215-101010-3.mcap"
    name.write_bytes(b"a finished run")
    with pytest.raises(RecordingError, match=r"fig9-20261215-101010\.mcap exists: give --out a new file name"):
        claim(name, suffix_if_taken=False)
    assert name.read_bytes() == b"a finished run"


def test_two_runs_started_in_the_same_second_write_two_files(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    class Frozen(datetime):
        @classmethod
        def now(cls, tz: object = None) -> Frozen:  # type: ignore[override]
            return cls(2026, 12, 15, 10, 10, 10)

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(runner, "datetime", Frozen)
    scenario = dataclasses.replace(load_scenario(SCENARIO), duration_s=3.0)
    start = threading.Barrier(2)
    results: list[RunResult] = []

    def one_run() -> None:
        start.wait()
        results.append(run_scenario(scenario, scenario_params(scenario), mode="inprocess"))

    threads = [threading.Thread(target=one_run) for _ in range(2)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(timeout=120)
    assert len(results) == 2
    outs = sorted(str(r.out) for r in results)
    assert outs == [f"runs/{SCENARIO}-20261215-101010-2.mcap", f"runs/{SCENARIO}-20261215-101010.mcap"]
    for out in outs:
        recording = read_recording(out)
        assert recording.complete
        assert [t.tick for t in recording.truths] == list(range(61))  # one run's ticks, once


def test_run_refuses_an_out_that_exists(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "taken.mcap"
    out.write_bytes(b"someone's recording")
    code = main(["run", SCENARIO, "--mode", "inprocess", "--duration", "1", "--out", str(out), "--quiet"])
    assert code == 2
    assert f"{out} exists: give --out a new file name, or remove the file" in capsys.readouterr().err
    assert out.read_bytes() == b"someone's recording"
