"""What the MCAP recorder costs: in-process ticks/s without it and with each way of writing.

Usage: python benchmarks/bench_recorder.py [--repeats 5]

For the 6-robot Fig. 12 hexagon and a 16-robot column (tests/cases/column-16.toml run for
60 s), runs ``deploy.runner.run_scenario`` in four ways, interleaved, ``--repeats`` times each:

- ``off``: no recording;
- ``mcap-py``: the recorder on the loop's thread, writing with the mcap package's pure-Python
  ``Writer`` (``PurePythonMcap`` below: the same channels, messages, metadata and flushes);
- ``foxglove``: the recorder on the loop's thread, writing with foxglove-sdk's compiled writer
  (recording/writer.py);
- ``process``: what ``formations run`` does, the recorder in its own process fed through a
  pipe (recording/sidecar.py), writing with foxglove-sdk's compiled writer, its CPU priority
  ``sidecar.CHILD_NICE`` below the run's;
- ``nice0``: the same with the child at the run's priority.

It prints the median and the range of:

- ticks/s of the lockstep loop (the run's ``wall_s``: world, agents, bus, codec and, when
  recording on the loop's thread, the recorder's callbacks and its flush every sim second);
- CPU of the run's thread per tick (the whole ``run_scenario``) and of the recorder process;
- the MCAP file's size per robot per sim second (zstd chunks, as written);
- each topic family's share of the uncompressed message bytes (diag, scene, sense, state,
  truth, cmd, tf; ``other`` is the clock, the map, commands, architecture and events).

The machine's load average is printed with the figures: on a shared machine the recorder
process competes for the second core, and the wall-clock figures move with the load.
"""

from __future__ import annotations

import argparse
import functools
import os
import re
import resource
import statistics
import tempfile
import time
from collections import Counter
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any
from unittest import mock

from mcap.writer import CompressionType, Writer

from deploy.runconfig import scenario_params
from deploy.runner import run_scenario
from deploy.scenario import Scenario, load_scenario, parse_scenario
from recording.reader import RecordedMessage, iter_messages
from recording.recorder import Recorder
from recording.sidecar import RecorderProcess
from recording.writer import McapFile

ROOT = Path(__file__).resolve().parent.parent
COLUMN_16 = ROOT / "tests" / "cases" / "column-16.toml"
FAMILIES = ("diag", "scene", "sense", "state", "truth", "cmd", "tf", "other")
MODES = ("off", "mcap-py", "foxglove", "process", "nice0")


class PurePythonChannel:
    def __init__(self, writer: Writer, channel_id: int) -> None:
        self.writer, self.channel_id = writer, channel_id

    def log(self, data: bytes, *, log_time: int) -> None:
        self.writer.add_message(channel_id=self.channel_id, log_time=log_time, data=data, publish_time=time.time_ns())


class PurePythonMcap:
    """recording.writer.McapFile's interface on the mcap package's pure-Python Writer (zstd)."""

    def __init__(self, stream: IO[bytes]) -> None:
        self.writer = Writer(stream, compression=CompressionType.ZSTD)
        self.writer.start(profile="", library="attractor-formations")
        self.schemas: dict[str, int] = {}

    def channel(
        self, topic: str, schema_name: str, schema_encoding: str, schema_data: bytes, message_encoding: str
    ) -> PurePythonChannel:
        if schema_name not in self.schemas:
            self.schemas[schema_name] = self.writer.register_schema(
                name=schema_name, encoding=schema_encoding, data=schema_data
            )
        channel_id = self.writer.register_channel(
            topic=topic, message_encoding=message_encoding, schema_id=self.schemas[schema_name]
        )
        return PurePythonChannel(self.writer, channel_id)

    def metadata(self, name: str, values: dict[str, str]) -> None:
        self.writer.add_metadata(name, values)

    def flush(self) -> None:
        self.writer.flush()  # type: ignore[no-untyped-call]

    def close(self) -> None:
        self.writer.finish()  # type: ignore[no-untyped-call]


@contextmanager
def recording_mode(mode: str) -> Iterator[None]:
    """``run_scenario`` records the ``mode`` way for the duration of the block."""
    recorder: Any = (
        Recorder
        if mode in ("mcap-py", "foxglove")
        else functools.partial(RecorderProcess, nice=0)
        if mode == "nice0"
        else RecorderProcess
    )
    writer: Any = PurePythonMcap if mode == "mcap-py" else McapFile
    with mock.patch("deploy.runner.RecorderProcess", recorder), mock.patch("recording.recorder.McapFile", writer):
        yield


def children_cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def column_16(duration_s: float = 60.0) -> Scenario:
    """16 robots in a column, from the test case's TOML with a longer run."""
    text, count = re.subn(r"(?m)^duration_s\s*=.*$", f"duration_s = {duration_s:g}", COLUMN_16.read_text())
    if count != 1:
        raise ValueError(f"{COLUMN_16}: expected one duration_s line, found {count}")
    return parse_scenario(text, COLUMN_16)


def family(topic: str) -> str:
    name = topic.rsplit("/", 1)[-1]
    return name if name in FAMILIES else "other"


@dataclass
class Runs:
    loop: list[float] = field(default_factory=list)
    """ticks/s of the lockstep loop"""
    cpu_us: list[float] = field(default_factory=list)
    """CPU of the run's thread per tick, whole run_scenario"""
    child_us: list[float] = field(default_factory=list)
    """CPU of the recorder process per tick, start-up included"""


@dataclass
class Measured:
    name: str
    robots: int
    ticks: int
    sim_s: float
    runs: dict[str, Runs]
    file_bytes: int
    message_bytes: Counter[str]
    message_count: int


def measure(scenario: Scenario, repeats: int, folder: Path) -> Measured:
    params = scenario_params(scenario)
    runs = {mode: Runs() for mode in MODES}
    out = folder / f"{scenario.name}.mcap"
    for _ in range(repeats):
        for mode in MODES:
            out.unlink(missing_ok=True)  # a recording is never overwritten: the scratch file goes first
            record = mode != "off"
            children, cpu = children_cpu_s(), time.thread_time()
            with recording_mode(mode):
                result = run_scenario(scenario, params, mode="inprocess", record=record, out=out if record else None)
            runs[mode].cpu_us.append((time.thread_time() - cpu) / scenario.ticks * 1e6)
            runs[mode].child_us.append((children_cpu_s() - children) / scenario.ticks * 1e6)
            runs[mode].loop.append(result.summary["ticks"] / result.summary["wall_s"])
    sizes: Counter[str] = Counter()
    count = 0
    for item in iter_messages(out):  # the last mode's file: formations run's own
        if isinstance(item, RecordedMessage):
            sizes[family(item.topic)] += len(item.data)
            count += 1
    return Measured(
        name=scenario.name,
        robots=len(scenario.robots),
        ticks=scenario.ticks,
        sim_s=scenario.ticks * scenario.dt,
        runs=runs,
        file_bytes=out.stat().st_size,
        message_bytes=sizes,
        message_count=count,
    )


def spread(values: list[float], unit: str = "") -> str:
    """median (min-max)"""
    return f"{statistics.median(values):,.0f}{unit} ({min(values):,.0f}-{max(values):,.0f})"


def print_tables(results: list[Measured], repeats: int, loads: list[float]) -> None:
    cores = os.cpu_count()
    print(
        f"in-process runs, median (min-max) of {repeats}; {cores} cores, load average {loads[0]:.2f} -> {loads[1]:.2f}"
    )
    print(
        f"{'scenario':16} {'robots':>6} {'recorder':>9} {'loop ticks/s':>22} {'of off':>7}"
        f" {'run CPU us/tick':>20} {'recorder CPU us/tick':>21}"
    )
    for m in results:
        off = statistics.median(m.runs["off"].loop)
        for mode, runs in m.runs.items():
            child = spread(runs.child_us) if mode in ("process", "nice0") else "-"
            print(
                f"{m.name:16} {m.robots:6d} {mode:>9} {spread(runs.loop):>22}"
                f" {statistics.median(runs.loop) / off:7.0%} {spread(runs.cpu_us):>20} {child:>21}"
            )
    print()
    print("MCAP size (file as written, zstd) and uncompressed message bytes, per robot per sim second")
    print(f"{'scenario':16} {'file MB':>8} {'messages':>9} {'file B/robot/s':>15} {'raw B/robot/s':>14} {'ratio':>6}")
    for m in results:
        raw = sum(m.message_bytes.values())
        print(
            f"{m.name:16} {m.file_bytes / 1e6:8.2f} {m.message_count:9,d}"
            f" {m.file_bytes / m.robots / m.sim_s:15,.0f} {raw / m.robots / m.sim_s:14,.0f}"
            f" {raw / m.file_bytes:5.1f}x"
        )
    print()
    print("share of the uncompressed message bytes by topic family")
    print(f"{'scenario':16} " + " ".join(f"{f:>6}" for f in FAMILIES))
    for m in results:
        raw = sum(m.message_bytes.values())
        print(f"{m.name:16} " + " ".join(f"{m.message_bytes[f] / raw:6.1%}" for f in FAMILIES))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    load_before = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(prefix="bench-recorder-") as folder:
        results = [
            measure(scenario, args.repeats, Path(folder)) for scenario in (load_scenario("fig12-hexagon"), column_16())
        ]
    print_tables(results, args.repeats, [load_before, os.getloadavg()[0]])


if __name__ == "__main__":
    main()
