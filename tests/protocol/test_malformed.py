"""Malformed input: counted per key, reported on /events at a bounded rate (protocol/malformed.py)."""

from __future__ import annotations

import re
import time
from dataclasses import replace
from pathlib import Path

from deploy.inprocess import run_inprocess
from deploy.runconfig import run_config, scenario_params
from deploy.scenario import load_scenario
from protocol.bus import InProcessBus
from protocol.keys import Keys
from protocol.malformed import MalformedLog
from recording.reader import RecordedMessage, iter_messages
from recording.recorder import Recorder
from recording.recorder_options import RecorderOptions

CASES = Path(__file__).parent.parent / "cases"
JUNK = b"\xc1 not msgpack"


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def _reported(texts: list[str]) -> int:
    """Messages the report lines account for: 1 for a single one, N for 'N malformed messages'."""
    total = 0
    for text in texts:
        many = re.match(r"(\d+) malformed messages", text)
        total += int(many.group(1)) if many else 1
    return total


def test_the_first_at_once_then_one_summary_a_second_and_the_rest_on_flush() -> None:
    clock = Clock()
    lines: list[str] = []
    strays = MalformedLog("test", lines.append, clock=clock)
    for k in range(5000):  # 5,000 messages over 5 s on three keys
        clock.t = k / 1000
        strays.note(("a", "b", "c")[k % 3], f"error {k}")
    assert lines[0] == "malformed message on a: error 0"
    assert 5 <= len(lines) <= 6, lines
    assert re.match(
        r"\d+ malformed messages \([abc] x\d+, [abc] x\d+, [abc] x\d+; \d+ in all\); the last on ", lines[1]
    ), lines[1]
    strays.flush()
    strays.flush()  # nothing left: no line
    assert len(lines) <= 7
    assert strays.counts == {"a": 1667, "b": 1667, "c": 1666} and strays.total == 5000
    assert _reported(lines) == 5000, "every message is in exactly one report"


def test_a_summary_names_at_most_five_keys_most_frequent_first() -> None:
    clock = Clock()
    lines: list[str] = []
    strays = MalformedLog("test", lines.append, clock=clock)
    strays.note("first", "x")
    for k in range(20):
        for _ in range(k + 1):
            strays.note(f"k{k:02d}", "x")
    strays.flush()
    assert lines[1].startswith(
        "210 malformed messages (k19 x20, k18 x19, k17 x18, k16 x17, k15 x16, 15 more keys; 211 in all)"
    )


def test_a_flood_of_junk_makes_a_few_events_and_every_message_is_counted(tmp_path: Path) -> None:
    scenario = replace(load_scenario(str(CASES / "c1-column-pair.toml")), duration_s=10)
    params = scenario_params(scenario)
    keys = Keys("flood")
    config = run_config(scenario, keys.run, params)
    recorder = Recorder(tmp_path / "flood.mcap", keys, config, RecorderOptions(start_ns=1_000_000_000))
    buses: list[InProcessBus] = []
    per_tick = 20
    flooded = [keys.sense(1), keys.state(0), keys.cmd(1), keys.team_command(), keys.diag(0)]

    def attach(bus: InProcessBus, keys: Keys) -> None:
        buses.append(bus)
        for key_expr in keys.recorded():
            bus.subscribe(key_expr, recorder.on_message)

    def flood() -> None:
        for key in flooded:
            for _ in range(per_tick):
                buses[0].publish(key, JUNK)

    started = time.monotonic()
    output = run_inprocess(scenario, params, run=keys.run, attach=attach, config=config, between_ticks=flood)
    recorder.close()
    wall_s = time.monotonic() - started
    sent = per_tick * scenario.ticks  # on each key (the last tick is followed by no flood)
    # agent 1: its sense, its leader's state, the team commands; agent 0: the team commands
    assert output.links["malformed"] == 3 * sent + sent
    # the world (robot 1's cmd, team commands): a truth counts what came before its tick began
    assert output.truth.truths[-1].malformed == 2 * (sent - per_tick)
    # robot 0's diag, the team commands (the recorder hears no state: those come in the truth)
    assert recorder.malformed == 2 * sent
    events = [
        m for m in iter_messages(tmp_path / "flood.mcap") if isinstance(m, RecordedMessage) and m.topic == "/events"
    ]
    # four processes, each: the first at once, at most one summary a second, one on close
    bound = 4 * (wall_s + 2)
    assert sum(b"malformed" in m.data for m in events) <= bound, (len(events), wall_s)
    assert len(events) <= bound + 1 < sent / 100  # and the run's own first line
