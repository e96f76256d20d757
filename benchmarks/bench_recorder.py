"""What the MCAP recorder costs: in-process ticks/s with and without it, and bytes per robot.

Usage: python benchmarks/bench_recorder.py [--repeats 3]

For the 6-robot Fig. 12 hexagon and a 16-robot column (tests/cases/column-16.toml run for
60 s), runs ``deploy.runner.run_scenario`` with ``record=False`` and ``record=True``
(interleaved, ``--repeats`` times each) and prints the medians:

- ticks/s of the lockstep loop (the run's ``wall_s``: world, agents, bus, codec and, when
  recording, the recorder's callbacks and its flush every sim second), and end to end
  (``run_scenario`` as a whole: also opening and finishing the file, and the measures);
- the MCAP file's size per robot per sim second (zstd chunks, as written);
- each topic family's share of the uncompressed message bytes (diag, scene, sense, state,
  truth, cmd, tf; ``other`` is the clock, the map, commands, architecture and events).
"""

from __future__ import annotations

import argparse
import re
import statistics
import tempfile
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

from deploy.runconfig import scenario_params
from deploy.runner import run_scenario
from deploy.scenario import Scenario, load_scenario, parse_scenario
from recording.reader import RecordedMessage, iter_messages

ROOT = Path(__file__).resolve().parent.parent
COLUMN_16 = ROOT / "tests" / "cases" / "column-16.toml"
FAMILIES = ("diag", "scene", "sense", "state", "truth", "cmd", "tf", "other")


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
class Measured:
    name: str
    robots: int
    ticks: int
    sim_s: float
    loop_plain: float
    loop_recorded: float
    e2e_plain: float
    e2e_recorded: float
    file_bytes: int
    message_bytes: Counter[str]
    message_count: int


def measure(scenario: Scenario, repeats: int, folder: Path) -> Measured:
    params = scenario_params(scenario)
    loops: dict[bool, list[float]] = {False: [], True: []}
    ends: dict[bool, list[float]] = {False: [], True: []}
    out = folder / f"{scenario.name}.mcap"
    for _ in range(repeats):
        for record in (False, True):
            out.unlink(missing_ok=True)  # a recording is never overwritten: the scratch file goes first
            started = time.perf_counter()
            result = run_scenario(scenario, params, mode="inprocess", record=record, out=out if record else None)
            ends[record].append(scenario.ticks / (time.perf_counter() - started))
            loops[record].append(result.summary["ticks"] / result.summary["wall_s"])
    sizes: Counter[str] = Counter()
    count = 0
    for item in iter_messages(out):
        if isinstance(item, RecordedMessage):
            sizes[family(item.topic)] += len(item.data)
            count += 1
    return Measured(
        name=scenario.name,
        robots=len(scenario.robots),
        ticks=scenario.ticks,
        sim_s=scenario.ticks * scenario.dt,
        loop_plain=statistics.median(loops[False]),
        loop_recorded=statistics.median(loops[True]),
        e2e_plain=statistics.median(ends[False]),
        e2e_recorded=statistics.median(ends[True]),
        file_bytes=out.stat().st_size,
        message_bytes=sizes,
        message_count=count,
    )


def print_tables(results: list[Measured], repeats: int) -> None:
    print(f"in-process ticks/s, median of {repeats} (loop = the lockstep loop; e2e = run_scenario whole)")
    print(
        f"{'scenario':16} {'robots':>6} {'ticks':>6} {'loop off':>9} {'loop on':>9} {'cost':>6}"
        f" {'e2e off':>9} {'e2e on':>9} {'cost':>6}"
    )
    for m in results:
        print(
            f"{m.name:16} {m.robots:6d} {m.ticks:6d} {m.loop_plain:9,.0f} {m.loop_recorded:9,.0f}"
            f" {1 - m.loop_recorded / m.loop_plain:6.0%} {m.e2e_plain:9,.0f} {m.e2e_recorded:9,.0f}"
            f" {1 - m.e2e_recorded / m.e2e_plain:6.0%}"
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
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench-recorder-") as folder:
        results = [
            measure(scenario, args.repeats, Path(folder)) for scenario in (load_scenario("fig12-hexagon"), column_16())
        ]
    print_tables(results, args.repeats)


if __name__ == "__main__":
    main()
