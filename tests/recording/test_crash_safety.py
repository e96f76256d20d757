"""A recording survives the end of its run: SIGKILL loses at most the last second, SIGTERM and
Ctrl-C finish the file, a normal end leaves it complete and indexed.

Each test starts ``formations run fig9-diamond-column --mode inprocess`` as its own OS
process, follows its progress on stderr, signals that PID (and, where it says so, the PID of
its recorder process, recording/sidecar.py) and reads the file back.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.summary import Summary

from deploy.report import report
from deploy.runconfig import scenario_params
from deploy.runner import run_scenario
from deploy.scenario import load_scenario
from recording.reader import RecordingError, read_recording

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = "fig9-diamond-column"
DT = 0.05
LONG_S = 2000
PROGRESS = re.compile(r"t =\s*([0-9]+(?:\.[0-9]+)?) /")
START_TIMEOUT_S = 60.0
EXIT_TIMEOUT_S = 30.0


def _formations() -> list[str]:
    script = Path(sys.executable).with_name("formations")
    return [str(script)] if script.is_file() else [sys.executable, "-m", "deploy.cli"]


def _default_sigint() -> None:
    # a child of a shell's background job inherits SIGINT ignored, and Python then installs no
    # KeyboardInterrupt handler: give the child the default disposition so Ctrl-C is Ctrl-C
    signal.signal(signal.SIGINT, signal.SIG_DFL)


class Run:
    """``formations run`` as a child process whose stderr progress is read as it comes."""

    def __init__(self, out: Path, duration_s: float = LONG_S, *extra: str) -> None:
        self.command = [
            sys.executable,
            "-m",
            "deploy.cli",
            "run",
            SCENARIO,
            "--mode",
            "inprocess",
            "--duration",
            str(duration_s),
            "--out",
            str(out),
            *extra,
        ]
        self.process = subprocess.Popen(
            self.command,
            cwd=ROOT,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            preexec_fn=_default_sigint,
        )
        self.stderr = ""
        self.progress: list[float] = []
        self._lock = threading.Lock()
        self._partial = ""
        self._partial_t = -1.0
        self._stdout: list[bytes] = []
        self._readers = [
            threading.Thread(target=self._read, daemon=True),
            threading.Thread(target=self._read_stdout, daemon=True),
        ]
        for reader in self._readers:
            reader.start()

    @property
    def stdout(self) -> bytes:
        return b"".join(self._stdout)

    def _read_stdout(self) -> None:
        assert self.process.stdout is not None
        while chunk := os.read(self.process.stdout.fileno(), 65536):
            self._stdout.append(chunk)

    def _read(self) -> None:
        assert self.process.stderr is not None
        fd = self.process.stderr.fileno()
        while True:
            chunk = os.read(fd, 4096)
            if not chunk:
                return
            text = chunk.decode(errors="replace")
            with self._lock:
                self.stderr += text
                pieces = re.split(r"[\r\n]", self._partial + text)
                self._partial = pieces.pop()
                for piece in pieces:
                    match = PROGRESS.search(piece)
                    if match:
                        self.progress.append(float(match.group(1)))
                # the line in progress counts once its number is whole (followed by " /")
                match = PROGRESS.search(self._partial)
                if match:
                    self._partial_t = float(match.group(1))

    @property
    def last_t(self) -> float:
        with self._lock:
            return max(self.progress[-1] if self.progress else -1.0, self._partial_t)

    def wait_for(self, t_s: float, timeout_s: float = START_TIMEOUT_S) -> float:
        """Block until the progress shows sim time >= t_s; the last t seen."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.last_t >= t_s:
                return self.last_t
            if self.process.poll() is not None:
                break
            time.sleep(0.02)
        raise AssertionError(
            f"`{' '.join(self.command)}` did not reach t >= {t_s} s within {timeout_s} s "
            f"(exit code {self.process.poll()}, last progress t = {self.last_t}); "
            f"stderr tail: {self.stderr[-800:]!r}"
        )

    def signal(self, signum: int) -> None:
        os.kill(self.process.pid, signum)

    def wait(self, timeout_s: float = EXIT_TIMEOUT_S) -> int:
        """The exit code; fails if the child is still running after ``timeout_s``."""
        try:
            code = self.process.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            raise AssertionError(
                f"pid {self.process.pid} still running {timeout_s} s on; stderr tail: {self.stderr[-800:]!r}"
            ) from None
        self._join()
        return code

    def _join(self) -> None:
        for reader in self._readers:
            reader.join(timeout=5)

    def stop(self) -> None:
        """Kill the child by its PID if it is still running, reap it and close its pipes."""
        if self.process.poll() is None:
            os.kill(self.process.pid, signal.SIGKILL)
        with contextlib.suppress(subprocess.TimeoutExpired):
            self.process.wait(timeout=10)
        self._join()
        for pipe in (self.process.stdout, self.process.stderr):
            if pipe is not None:
                pipe.close()


def recorder_pid(run: Run, timeout_s: float = START_TIMEOUT_S) -> int:
    """The PID of the run's recorder process (its one child)."""
    pid = run.process.pid
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with contextlib.suppress(OSError):
            children = Path(f"/proc/{pid}/task/{pid}/children").read_text().split()
            if len(children) == 1:
                return int(children[0])
        time.sleep(0.02)
    raise AssertionError(f"pid {pid} has no single recorder child within {timeout_s} s")


def _cpu_ticks(pid: int) -> int | None:
    """utime + stime of ``pid``, or None once it has exited (gone or a zombie)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return None if fields[0] in ("Z", "X") else int(fields[11]) + int(fields[12])


def wait_exited(pid: int, timeout_s: float = EXIT_TIMEOUT_S) -> None:
    deadline = time.monotonic() + timeout_s
    while _cpu_ticks(pid) is not None:
        if time.monotonic() > deadline:
            raise AssertionError(f"recorder pid {pid} still running {timeout_s} s on")
        time.sleep(0.02)


def wait_idle(pid: int, timeout_s: float = EXIT_TIMEOUT_S) -> None:
    """Until ``pid`` uses no CPU for half a second (a recorder that has drained its pipe)."""
    deadline = time.monotonic() + timeout_s
    last = _cpu_ticks(pid)
    while time.monotonic() < deadline:
        time.sleep(0.5)
        now = _cpu_ticks(pid)
        if now == last:
            return
        last = now
    raise AssertionError(f"recorder pid {pid} still busy {timeout_s} s on")


def summary_of(path: Path) -> Summary | None:
    """The file's summary section, or None when it has none (a cut-off file)."""
    with open(path, "rb") as stream:
        try:
            return make_reader(stream).get_summary()
        except McapError:
            return None


def formations_report(path: Path) -> dict[str, Any]:
    done = subprocess.run(
        [*_formations(), "report", str(path), "--json"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
        stdin=subprocess.DEVNULL,
    )
    assert done.returncode in (0, 3), f"formations report exited {done.returncode}: {done.stderr}"
    result: dict[str, Any] = json.loads(done.stdout)
    # 0 for a complete run, 3 (EXIT_INCOMPLETE) for one with gaps: the status is the summary's
    assert done.returncode == (0 if result["complete"] else 3), (done.returncode, result["gaps"])
    return result


def assert_complete(path: Path, run_complete: bool = True) -> dict[str, Any]:
    """The file is finished and every recorded tick is in it; ``run_complete``: the run also
    reached its duration (a signal ends it early: the summary says so, with the gap)."""
    summary = summary_of(path)
    assert summary is not None, f"{path} has no summary: the file was not finished"
    assert summary.statistics is not None
    recording = read_recording(path)
    assert recording.complete
    assert summary.statistics.channel_message_counts
    truth_channel = next(c for c, ch in summary.channels.items() if ch.topic == "/world/truth")
    assert summary.statistics.channel_message_counts[truth_channel] == len(recording.truths)
    assert [t.tick for t in recording.truths] == list(range(len(recording.truths)))
    measures = formations_report(path)
    assert measures["recording_finished"] is True
    assert measures["complete"] is run_complete
    if not run_complete:
        assert [g["why"] for g in measures["gaps"]] == ["the run ended before its duration"]
        assert measures["gaps"][0]["from_tick"] == len(recording.truths)
        assert measures["converged"] is False
    assert measures["ticks"] == len(recording.truths) - 1
    return measures


def test_sigkill_loses_at_most_the_last_second(tmp_path: Path) -> None:
    """SIGKILL of the run: its recorder process gets the end of the pipe and finishes the file."""
    path = tmp_path / "killed.mcap"
    run = Run(path)
    try:
        last_t = run.wait_for(100.0)
        recorder = recorder_pid(run)
        run.signal(signal.SIGKILL)
        code = run.wait()
        last_t = max(last_t, run.last_t)
        wait_exited(recorder)
    finally:
        run.stop()
    assert code == -signal.SIGKILL
    measures = assert_complete(path, run_complete=False)
    assert measures["ticks"] >= round((last_t - 1.0) / DT), (measures["ticks"], last_t)
    assert measures["ticks"] < round(LONG_S / DT)
    assert measures["scenario"] == SCENARIO
    assert [p["formation"] for p in measures["phases"]] == ["line", "diamond", "column"]


def test_sigkill_of_the_run_and_its_recorder_leaves_a_readable_cut_file(tmp_path: Path) -> None:
    """SIGKILL of the recorder process too: the file is cut at its last flush, a sim second."""
    path = tmp_path / "killed-both.mcap"
    run = Run(path)
    try:
        run.wait_for(100.0)
        recorder = recorder_pid(run)
        run.signal(signal.SIGSTOP)  # the run stops sending; the recorder drains the pipe
        wait_idle(recorder)
        last_t = run.last_t
        os.kill(recorder, signal.SIGKILL)
        run.signal(signal.SIGKILL)
        code = run.wait()
        wait_exited(recorder)
    finally:
        run.stop()
    assert code == -signal.SIGKILL
    assert summary_of(path) is None, "a SIGKILLed writer cannot have written the summary"
    measures = formations_report(path)
    assert measures["complete"] is False
    assert measures["recording_finished"] is False
    assert measures["ticks"] >= round((last_t - 1.0) / DT), (measures["ticks"], last_t)
    assert measures["ticks"] < round(LONG_S / DT)
    assert measures["scenario"] == SCENARIO
    assert [p["formation"] for p in measures["phases"]] == ["line", "diamond", "column"]
    recording = read_recording(path)
    assert not recording.complete
    assert [t.tick for t in recording.truths] == list(range(len(recording.truths)))
    assert len(recording.truths) - 1 == measures["ticks"]


@pytest.mark.parametrize(
    ("signum", "exit_code"), [(signal.SIGTERM, 143), (signal.SIGINT, 130)], ids=["sigterm", "sigint"]
)
def test_a_signal_finishes_the_file(tmp_path: Path, signum: int, exit_code: int) -> None:
    path = tmp_path / f"signal-{signum}.mcap"
    run = Run(path)
    try:
        last_t = run.wait_for(50.0)
        run.signal(signum)
        code = run.wait()
    finally:
        run.stop()
    assert code == exit_code, f"exit code {code}; stderr tail: {run.stderr[-800:]!r}"
    measures = assert_complete(path, run_complete=False)
    assert measures["ticks"] >= round(last_t / DT)
    assert measures["ticks"] < round(LONG_S / DT)


def test_a_normal_end_is_complete_and_indexed(tmp_path: Path) -> None:
    path = tmp_path / "normal.mcap"
    run = Run(path, 25, "--json")
    try:
        code = run.wait(timeout_s=60)
    finally:
        run.stop()
    assert code == 0, f"exit code {code}; stderr tail: {run.stderr[-800:]!r}"
    measures = assert_complete(path)
    live = json.loads(run.stdout)
    assert measures["ticks"] == live["ticks"] == 500
    assert [p["formation"] for p in measures["phases"]] == ["line", "diamond"]
    volatile = ("wall_s", "out", "recording", "recording_finished", "messages")
    assert {k: v for k, v in measures.items() if k not in volatile} == {
        k: v for k, v in live.items() if k not in volatile
    }


def test_a_file_cut_anywhere_reads_back_as_a_contiguous_prefix(tmp_path: Path) -> None:
    """What a crash can leave, deterministically: the file cut at any byte."""
    scenario = dataclasses.replace(load_scenario(SCENARIO), duration_s=10)
    whole = tmp_path / "whole.mcap"
    run_scenario(scenario, scenario_params(scenario), out=whole)
    data = whole.read_bytes()
    cut = tmp_path / "cut.mcap"
    offsets = [*range(8, len(data), max(1, len(data) // 60)), len(data) - 9, len(data) - 1]
    previous = 0
    for offset in offsets:
        cut.write_bytes(data[:offset])
        try:
            recording = read_recording(cut)
        except RecordingError:
            assert previous == 0, f"cut at {offset}: unreadable after a readable shorter cut"
            continue
        ticks = [t.tick for t in recording.truths]
        assert ticks == list(range(len(ticks))), f"cut at {offset}: ticks not contiguous from 0"
        assert len(ticks) >= previous, f"cut at {offset}: fewer ticks than a shorter cut"
        assert not recording.complete, f"cut at {offset} of {len(data)}: claims to be complete"
        measures = report(cut)
        assert measures["ticks"] == len(ticks) - 1 and measures["complete"] is False
        assert measures["gaps"] and measures["converged"] is False
        previous = len(ticks)
    assert previous == scenario.ticks + 1, "a cut in the summary section still has every tick"
    assert report(whole)["complete"] is True
