"""One run of a scenario, recorded: what ``formations run`` does, whatever the mode.

The recording is always left complete: a normal end, Ctrl-C and SIGTERM all
finish the MCAP file (SIGTERM is turned into an orderly exit).
"""

from __future__ import annotations

import json
import signal
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from types import FrameType
from typing import Any

import msgspec

from agents.params import Params
from deploy.inprocess import Hold, run_inprocess
from deploy.runconfig import phase_specs, run_config
from deploy.scenario import Scenario
from deploy.summary import summarize, timeline
from protocol.bus import InProcessBus
from protocol.keys import Keys
from recording.paths import claim
from recording.recorder_options import RecorderOptions
from recording.sidecar import RecorderProcess
from recording.truth_log import TruthLog

RUNS_DIR = Path("runs")


def default_out(scenario: Scenario) -> Path:
    """runs/<scenario>-<time>.mcap (``claim`` adds a suffix if a run of the same second has it)."""
    return RUNS_DIR / f"{scenario.name}-{datetime.now().strftime('%Y%m%d-%H%M%S')}.mcap"


@contextmanager
def sigterm_exits() -> Iterator[None]:
    """Within the block SIGTERM raises SystemExit(143), so ``finally`` clauses run."""

    def handler(signum: int, frame: FrameType | None) -> None:
        raise SystemExit(128 + signum)

    try:
        previous = signal.signal(signal.SIGTERM, handler)
    except ValueError:  # not the main thread
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


@contextmanager
def signals_between_ticks() -> Iterator[Callable[[], None]]:
    """SIGTERM and SIGINT are noted, and raised (SystemExit(143), KeyboardInterrupt) only when
    the check this yields is called, between two ticks: a signal raised inside the recorder's
    write would leave its current chunk half built, and the file unreadable past it."""
    caught: list[int] = []

    def note(signum: int, frame: FrameType | None) -> None:
        caught.append(signum)

    def check() -> None:
        if caught:
            if caught[0] == signal.SIGINT:
                raise KeyboardInterrupt
            raise SystemExit(128 + caught[0])

    try:
        previous = {signum: signal.signal(signum, note) for signum in (signal.SIGTERM, signal.SIGINT)}
    except ValueError:  # not the main thread
        yield lambda: None
        return
    try:
        yield check
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


@dataclass
class RunResult:
    summary: dict[str, Any]
    out: Path | None
    truth: TruthLog | None = None
    """An in-process run's truth stream (the arrays of a run measured without a recording)."""


def run_metadata(scenario: Scenario, mode: str, paper_literal: bool) -> dict[str, str]:
    return {
        "mode": mode,
        "paper_literal": json.dumps(paper_literal),
        "phases": msgspec.json.encode(phase_specs(scenario)).decode(),
        "duration_s": repr(scenario.duration_s),
    }


def run_scenario(
    scenario: Scenario,
    params: Params,
    *,
    mode: str = "inprocess",
    out: Path | None = None,
    record: bool = True,
    paper_literal: bool = False,
    progress: Callable[[int, int], None] | None = None,
    live_port: int | None = None,
    hold: Hold | None = None,
) -> RunResult:
    """Run, record to ``out`` (default runs/<scenario>-<time>.mcap) and measure; ``hold``: a
    driven run's hook before every tick (deploy/live_inprocess.py)."""
    run = f"{scenario.name}-{scenario.seed}".replace(".", "_")
    keys = Keys(run)
    config = run_config(scenario, run, params, run_metadata(scenario, mode, paper_literal))
    recorder: RecorderProcess | None = None
    if record:
        out = claim(out or default_out(scenario), suffix_if_taken=out is None)
        options = RecorderOptions(start_ns=time.time_ns(), live_port=live_port, claimed=True)
        recorder = RecorderProcess(out, keys, config, options)

    def attach(bus: InProcessBus, keys: Keys) -> None:
        if recorder is not None:
            for key_expr in keys.recorded():
                bus.subscribe(key_expr, recorder.on_message)

    try:
        with signals_between_ticks() as check:
            output = run_inprocess(
                scenario,
                params,
                run=run,
                progress=progress,
                attach=attach,
                config=config,
                between_ticks=check,
                hold=hold,
            )
    finally:
        if recorder is not None:
            recorder.close()
    truth = output.truth
    line = timeline(
        [t.tick for t in truth.truths],
        truth.poses(),
        truth.contacts(),
        len(scenario.robots),
        scenario.dt,
        scenario.ticks,
    )
    summary = summarize(
        line.poses,
        line.contacts,
        phase_specs(scenario),
        [r.radius for r in scenario.robots],
        scenario.dt,
        gaps=line.gaps,
        applied=output.applied,
        scenario=scenario.name,
        mode=mode,
        seed=scenario.seed,
        paper_literal=paper_literal,
        wall_s=round(output.wall_s, 4),
        messages=output.messages,
        links=output.links,
    )
    if out is not None:
        summary["out"] = str(out)
    return RunResult(summary, out, truth)


def progress_printer(scenario: Scenario, quiet: bool) -> Callable[[int, int], None]:
    """Progress on stderr: one line redrawn on a terminal, a line per 10 sim seconds otherwise."""
    started = time.perf_counter()
    terminal = sys.stderr.isatty()
    shown = {"tick": -1}

    def show(tick: int, total: int) -> None:
        if quiet or tick == shown["tick"]:
            return
        if not terminal and tick // round(10 / scenario.dt) == shown["tick"] // round(10 / scenario.dt):
            return
        shown["tick"] = tick
        elapsed = time.perf_counter() - started
        rate = tick / elapsed if elapsed > 0 else 0.0
        text = f"  t = {tick * scenario.dt:7.1f} / {scenario.duration_s:.0f} s sim  ({rate:,.0f} ticks/s)"
        print(f"\r{text}" if terminal else text, end="" if terminal else "\n", file=sys.stderr, flush=True)

    return show
