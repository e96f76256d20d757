"""Property test (issue 10): every paper scenario file, mutated (values incl. NaN, inf, huge and
negative numbers, wrong types, missing and unknown keys, raw bytes), with mutated options of
``formations run``: the exit status is 0 or 2, no traceback ever reaches the user, and a run that
exits 0 has a complete, consistent summary. In-process, short runs, derandomized: deterministic.

The number of distinct bad inputs tried is printed (``-s``) and checked by the last test."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from agents.params import Params
from deploy.cli import main
from deploy.scenario import SCENARIO_DIR, paper_scenarios

BAD_INPUTS: set[tuple[bytes, tuple[str, ...]]] = set()
GOOD_RUNS: set[tuple[bytes, tuple[str, ...]]] = set()
MIN_DISTINCT_BAD = 1000

NUMBERS = [
    "nan",
    "inf",
    "-inf",
    "1e300",
    "-1e300",
    "-1",
    "0",
    "1",
    "2",
    "0.5",
    "-0.5",
    "1e-300",
    "0.05",
    "3",
    "7",
    "100",
    "1024",
    "1025",
    "99999999999999999999",
    "-0.0",
    "0.3",
]
OTHERS = [
    "true",
    "false",
    '"x"',
    '""',
    "[]",
    "[1, 2]",
    "[nan, 0]",
    "[1e300, 0, 0]",
    "{}",
    "{a = 1}",
    "1979-05-27",
    '"column"',
    '"line"',
    "[0, 0]",
    "[[0, 0, 0]]",
    '"\\u0000"',
]
KEYS = [
    "duration_s",
    "dt",
    "seed",
    "count",
    "radius",
    "start_d",
    "bounds",
    "at",
    "d",
    "at_s",
    "tolerance",
    "hold_s",
    "converge_within_s",
    "range_m",
    "rays",
    "noise_std_m",
    "formation",
    "k_line",
    "drop",
    "robot",
    "action",
    "duraton_s",
    "colour",
    "side",
    "theta_deg",
    "judged",
]
TABLES = [
    "[scenario]",
    "[team]",
    "[arena]",
    "[target]",
    "[sensors]",
    "[params]",
    "[[phase]]",
    "[[fault]]",
    "[[process_fault]]",
    "[scenery]",
    "[[phases]]",
]
PARAMS = [*Params().as_dict(), "beta1", "k_coll", "", "dt"]
SMALL_DURATIONS = ["0.05", "0.3", "1", "1.5"]
BLOCKS = [
    (
        "[[fault]]",
        [
            "sender",
            "receiver",
            "from_s",
            "until_s",
            "drop",
            "latency",
            "jitter",
            "burst_enter",
            "burst_exit",
            "duplicate",
            "reorder",
        ],
    ),
    ("[[process_fault]]", ["robot", "at_s", "action"]),
    (
        "[[phase]]",
        [
            "at_s",
            "formation",
            "d",
            "side",
            "theta_deg",
            "order",
            "target",
            "relations",
            "converge_within_s",
            "hold_s",
            "tolerance",
            "judged",
        ],
    ),
]
BLOCK_VALUES = {
    "sender": ['"*"', '"1"', "1", '"["'],
    "receiver": ['"*"', '"0"', "0"],
    "from_s": ["0", "0.5", "2"],
    "until_s": ["0.2", "1", "1e12"],
    "drop": ["0.3", "1"],
    "latency": ["2", "0"],
    "jitter": ["1", "3"],
    "burst_enter": ["0.1"],
    "burst_exit": ["0.5"],
    "duplicate": ["0.5"],
    "reorder": ["0.5"],
    "robot": ["0", "1", "3", "9"],
    "at_s": ["0", "0.5", "0.9", "50"],
    "action": ['"kill"', '"freeze"', '"restart"', '"explode"'],
    "formation": ['"line"', '"column"', '"diamond"', '"hexagon"', '"colum"'],
    "d": ["0.5", "0", "0.1"],
    "side": ["1", "-1", "0"],
    "theta_deg": ["45", "80", "-30"],
    "order": ["[0, 1, 2, 3]", "[0, 0, 1, 2]", "[3]"],
    "target": ["[5.0, 0.0]", "[1e5, 0]"],
    "converge_within_s": ["5", "0"],
    "hold_s": ["0", "1"],
    "tolerance": ["0.5", "0"],
    "judged": ["false", "true", "0"],
    "relations": [
        '[{robot = 0}, {robot = 1, leader = 0, kind = "line"}, {robot = 2, leader = 1, kind = "line", '
        'side = -1}, {robot = 3, leader = 2, kind = "column"}]',
        '[{robot = 0}, {robot = 1, leader = 1, kind = "column"}]',
        '[{robot = 0, kind = "line"}]',
    ],
}

value = st.sampled_from(NUMBERS + OTHERS) | st.floats(allow_nan=True, allow_infinity=True).map(repr)
number_token = re.compile(r"(?<![\w.])-?\d+(?:\.\d+)?(?:e[+-]?\d+)?(?![\w.])")
assignment = re.compile(r"^(\s*)(\w+)(\s*=\s*)(.*)$")


def _pick_assignment(draw: st.DrawFn, lines: list[str], assigned: list[int]) -> tuple[int, re.Match[str]]:
    """One of the file's ``key = value`` lines, drawn, and its match."""
    k = draw(st.sampled_from(assigned))
    m = assignment.match(lines[k])
    assert m is not None
    return k, m


@st.composite
def scenario_bytes(draw: st.DrawFn) -> bytes:
    """A paper scenario's text with up to three mutations (none: the options alone are fuzzed)."""
    name = draw(st.sampled_from(paper_scenarios()))
    lines = (SCENARIO_DIR / f"{name}.toml").read_text().splitlines()
    raw: bytes | None = None
    for _ in range(draw(st.sampled_from([0, 0, 1, 1, 2, 3]))):
        kind = draw(
            st.sampled_from(
                ["value", "value", "number", "number", "delete", "rename", "unknown", "table", "bytes", "block"]
            )
        )
        assigned = [k for k, line in enumerate(lines) if assignment.match(line)]
        if kind == "value" and assigned:
            k, m = _pick_assignment(draw, lines, assigned)
            lines[k] = f"{m.group(1)}{m.group(2)}{m.group(3)}{draw(value)}"
        elif kind == "number":
            spots = [
                (k, hit.span())
                for k, line in enumerate(lines)
                if not line.lstrip().startswith("#")
                for hit in number_token.finditer(line)
            ]
            if spots:
                k, (a, b) = draw(st.sampled_from(spots))
                lines[k] = lines[k][:a] + draw(st.sampled_from(NUMBERS)) + lines[k][b:]
        elif kind == "delete" and assigned:
            del lines[draw(st.sampled_from(assigned))]
        elif kind == "rename" and assigned:
            k, m = _pick_assignment(draw, lines, assigned)
            lines[k] = f"{m.group(1)}{draw(st.sampled_from(KEYS))}{m.group(3)}{m.group(4)}"
        elif kind == "unknown":
            k = draw(st.integers(0, len(lines)))
            lines.insert(k, f"{draw(st.sampled_from(KEYS))} = {draw(value)}")
        elif kind == "table":
            k = draw(st.integers(0, len(lines)))
            lines.insert(k, draw(st.sampled_from(TABLES)))
        elif kind == "block":  # a whole [[fault]], [[process_fault]] or [[phase]] table
            table, fields = draw(st.sampled_from(BLOCKS))
            chosen = draw(st.lists(st.sampled_from(fields), min_size=1, max_size=len(fields), unique=True))
            lines += ["", table, *(f"{key} = {draw(st.sampled_from(BLOCK_VALUES[key]) | value)}" for key in chosen)]
        elif kind == "bytes":
            data = bytearray("\n".join(lines).encode())
            at = draw(st.integers(0, len(data)))
            data[at:at] = draw(st.binary(min_size=1, max_size=8))
            raw = bytes(data)
    return raw if raw is not None else "\n".join(lines).encode()


PAIRS = ["0.1,0.5", "1,0", "nan,1", "0,inf", "2,3", "0.2,0.9", "0.5,0.5", "x"]
fault_option = st.one_of(
    st.tuples(
        st.sampled_from(["--drop", "--latency", "--jitter", "--duplicate", "--reorder"]), st.sampled_from(NUMBERS[:12])
    ),
    st.tuples(st.sampled_from(["--burst", "--fault-window"]), st.sampled_from(PAIRS)),
)
option = st.one_of(
    fault_option,
    fault_option,
    fault_option,
    st.tuples(st.just("--duration"), st.sampled_from(NUMBERS + SMALL_DURATIONS + ["x"])).filter(
        lambda o: o[1] in SMALL_DURATIONS or o[1] not in ("100", "1024", "1025", "99999999999999999999", "7", "3", "2")
    ),
    st.tuples(st.just("--seed"), st.sampled_from(["-1", "0", "1", "4294967296", "nan", "2"])),
    st.tuples(
        st.just("--set"),
        st.builds(
            lambda n, v: f"{n}={v}", st.sampled_from(PARAMS), st.sampled_from(NUMBERS + ["true", "false", "x", ""])
        ),
    ),
    st.tuples(
        st.sampled_from(["--drop", "--latency", "--jitter", "--duplicate", "--reorder"]), st.sampled_from(NUMBERS)
    ),
    st.tuples(st.just("--speed"), st.sampled_from(["nan", "0", "-1", "2", "1e300"])),
    st.tuples(
        st.just("--connect"),
        st.sampled_from(["garbage", "tcp/127.0.0.1:7447", "tcp/:0", "udp/host:70000", "", "tcp/127.0.0.1:7447"]),
    ),
    st.tuples(
        st.just("--out"),
        st.sampled_from(["/proc/version", "/", "/proc/self/status", "{tmp}/run.mcap", "{tmp}/new/run.mcap"]),
    ),
)


def _formations(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    try:
        code = main(args)
    except SystemExit as stop:  # argparse's own refusals: exit 2 with a usage line
        code = int(stop.code or 0)
    out, err = capsys.readouterr()
    return code, out, err


@settings(
    max_examples=1500,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.function_scoped_fixture],
)
@given(text=scenario_bytes(), options=st.lists(option, max_size=4))
def test_mutated_scenarios_and_options_exit_0_or_2_never_a_traceback(
    text: bytes, options: list[tuple[str, str]], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "mutated.toml"
    path.write_bytes(text)
    flat = tuple(a.replace("{tmp}", str(tmp_path)) for o in options for a in o)
    # a short run unless the options name a duration (always a short or a bad one)
    args = ["run", str(path), "--mode", "inprocess", "--no-record", "--quiet", "--json", "--duration", "1", *flat]
    code, out, err = _formations(args, capsys)
    assert "Traceback" not in err + out
    assert code in (0, 2), (code, err[-2000:])
    if code == 2:
        assert err.startswith("formations: ") or "usage: formations" in err, err
        BAD_INPUTS.add((text, tuple(a for o in options for a in o)))
        return
    GOOD_RUNS.add((text, tuple(a for o in options for a in o)))
    summary = json.loads(out)
    assert summary["complete"] is True and summary["gaps"] == []
    durations = [float(v) for k, v in options if k == "--duration"] or [1.0]
    dt = summary["sim_s"] / summary["ticks"]
    assert summary["ticks"] == round(durations[-1] / dt)
    assert isinstance(summary["converged"], bool)
    for phase in summary["phases"]:
        assert phase["command_applied"] is True  # a validated command is always applied
        if phase["converged"]:
            assert phase["settling_s"] is not None and phase["final_within_tolerance"]
    if summary["converged"]:
        assert all(p["converged"] and p["on_time"] for p in summary["phases"] if p["counts"])


def test_the_fuzz_tried_enough_distinct_bad_inputs() -> None:
    print(
        f"\nfuzz: {len(BAD_INPUTS)} distinct bad inputs refused with exit 2, "
        f"{len(GOOD_RUNS)} distinct good inputs ran to a complete summary, no traceback"
    )
    if not BAD_INPUTS and not GOOD_RUNS:
        pytest.skip("run with the property test above")
    assert len(BAD_INPUTS) >= MIN_DISTINCT_BAD
    assert GOOD_RUNS, "the mutations always broke the file: the property was never tested on a run"


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> bytes:
    out = tmp_path_factory.mktemp("fuzz") / "short.mcap"
    assert main(["run", "--mode", "inprocess", "--quiet", "--duration", "2", "--out", str(out)]) == 0
    return out.read_bytes()


@settings(
    max_examples=200,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
@given(cut=st.integers(0, 100), flips=st.lists(st.tuples(st.integers(0, 10**6), st.integers(0, 255)), max_size=6))
def test_damaged_recordings_get_a_report_or_a_message(
    recording: bytes, cut: int, flips: list[tuple[int, int]], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Truncated anywhere, bytes overwritten anywhere: `formations report` measures what is
    readable (0, or 3 when the run is incomplete) or says why it cannot (2); never a traceback."""
    data = bytearray(recording[: max(1, len(recording) * cut // 100)])
    for at, byte in flips:
        data[at % len(data)] = byte
    path = tmp_path / "damaged.mcap"
    path.write_bytes(bytes(data))
    code, out, err = _formations(["report", str(path), "--json"], capsys)
    assert code in (0, 2, 3) and "Traceback" not in err + out, (code, err)
    if code == 2:
        assert err.startswith("formations: ")
    else:
        summary = json.loads(out)
        assert summary["complete"] is (code == 0)
