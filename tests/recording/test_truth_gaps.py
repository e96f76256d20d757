"""A recording that lost truths on the way (a distributed run's truth dropped under load) is
incomplete: the summary and `formations report` name every missing stretch, the exit status is 3
and no verdict says converged. The recorder is fed a real run's messages with truths held back,
and the world's end (``run/control``) as a distributed world announces it."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import pytest

from deploy.cli import main
from deploy.report import report
from deploy.summary import GAP_ENDED_EARLY, GAP_LOST, GAP_UNRECORDED
from protocol.codec import decode_any, encode
from protocol.keys import Keys
from protocol.messages import Control, Truth, WorldTick
from recording.recorder import Recorder
from recording.recorder_options import RecorderOptions
from tests.recording.test_sidecar import _traffic

SECONDS = 20.0
TICKS = 400  # fig9 at dt = 0.05 s


@pytest.fixture(scope="module")
def traffic() -> tuple[Keys, object, list[tuple[str, bytes]]]:
    return _traffic(SECONDS)


def _record(
    path: Path,
    traffic: tuple[Keys, object, list[tuple[str, bytes]]],
    keep: Callable[[str, object], bool],
    end_tick: int | None = TICKS,
) -> Path:
    """The run's messages through an in-thread Recorder, those ``keep`` refuses left out; then
    the world's end at ``end_tick`` (None: no end, as an in-process run has none)."""
    keys, config, received = traffic
    recorder = Recorder(path, keys, config, RecorderOptions(start_ns=1_700_000_000_000_000_000))  # type: ignore[arg-type]
    for key, payload in received:
        message = decode_any(payload) if key.endswith(("world/truth", "world/tick")) else None
        if keep(key, message):
            recorder.on_message(key, payload)
    if end_tick is not None:
        recorder.on_message(keys.control(), encode(Control(action="end", tick=end_tick)))
    recorder.close()
    return path


def _truth_outside(first: int, last: int) -> Callable[[str, object], bool]:
    return lambda key, message: not (isinstance(message, Truth) and first <= message.tick <= last)


def _gaps(summary: dict[str, object]) -> list[tuple[int, int, int, str]]:
    return [(g["from_tick"], g["to_tick"], g["ticks"], g["why"]) for g in summary["gaps"]]  # type: ignore[attr-defined, index]


def test_the_whole_run_recorded_is_complete(
    tmp_path: Path, traffic: tuple[Keys, object, list[tuple[str, bytes]]]
) -> None:
    """The control of the test: nothing left out, no gap, the verdict of the run itself."""
    summary = report(_record(tmp_path / "whole.mcap", traffic, lambda key, message: True))
    assert summary["complete"] is True and summary["gaps"] == [] and summary["ticks"] == TICKS
    assert summary["converged"] is True, summary["phases"]


def test_truths_lost_mid_run_are_named_and_the_run_is_incomplete(
    tmp_path: Path, traffic: tuple[Keys, object, list[tuple[str, bytes]]], capsys: pytest.CaptureFixture[str]
) -> None:
    path = _record(tmp_path / "hole.mcap", traffic, _truth_outside(143, 331))
    summary = report(path)
    assert _gaps(summary) == [(143, 331, 189, GAP_LOST)]
    assert summary["complete"] is False and summary["converged"] is False
    assert summary["ticks"] == TICKS
    (line,) = summary["phases"]
    assert line["missing_ticks"] == 189
    assert main(["report", str(path)]) == 3
    out = capsys.readouterr().out
    assert "INCOMPLETE: truth missing ticks 143-331 (189 ticks, 7.15-16.55 s)" in out
    assert "(189 ticks without truth)" in out and "converged: NO" in out
    assert main(["report", "--json", str(path)]) == 3
    assert _gaps(json.loads(capsys.readouterr().out)) == [(143, 331, 189, GAP_LOST)]


def test_truths_that_end_before_the_worlds_end_are_lost_not_an_early_end(
    tmp_path: Path, traffic: tuple[Keys, object, list[tuple[str, bytes]]], capsys: pytest.CaptureFixture[str]
) -> None:
    """Truths stop at tick 305 of 400, but the world ran to 400 (its end is in the file): the
    missing end is lost truth, the run's last phase has no known end, the verdict is not yes."""
    path = _record(tmp_path / "tail.mcap", traffic, _truth_outside(306, TICKS))
    summary = report(path)
    assert _gaps(summary) == [(306, TICKS, 95, GAP_LOST)]
    assert summary["complete"] is False and summary["converged"] is False and summary["ticks"] == TICKS
    (line,) = summary["phases"]
    assert line["end_recorded"] is False and line["converged"] is False
    assert main(["report", str(path)]) == 3
    out = capsys.readouterr().out
    assert "INCOMPLETE: truth missing ticks 306-400 (95 ticks" in out and "UNKNOWN" in out


def test_the_worlds_clock_dates_lost_truths_without_an_end(
    tmp_path: Path, traffic: tuple[Keys, object, list[tuple[str, bytes]]]
) -> None:
    """No end in the file (an in-process run has none): the world's latest clock tick says how far
    it ran (a tick's truth goes out with the next clock tick, so up to tick 349 of clock tick 350);
    truths lost before it are lost, the rest of the duration is an early end."""
    path = _record(
        tmp_path / "clock.mcap",
        traffic,
        lambda key, message: (
            not (isinstance(message, Truth | WorldTick) and message.tick > 350)
            and not (isinstance(message, Truth) and message.tick > 300)
        ),
        end_tick=None,
    )
    assert _gaps(report(path)) == [(301, 349, 49, GAP_LOST), (350, TICKS, 51, GAP_ENDED_EARLY)]


def test_without_the_worlds_clock_a_hole_is_unrecorded_ticks(
    tmp_path: Path, traffic: tuple[Keys, object, list[tuple[str, bytes]]]
) -> None:
    path = _record(
        tmp_path / "bare.mcap",
        traffic,
        lambda key, message: not isinstance(message, WorldTick) and _truth_outside(10, 19)(key, message),
        end_tick=None,
    )
    summary = report(path)
    assert _gaps(summary) == [(10, 19, 10, GAP_UNRECORDED)]
    assert summary["complete"] is False and summary["converged"] is False
