"""The summary never lies (issue 10): gaps make a run incomplete (exit 3), a refused command
is not a converged phase, a settled phase that drifted is not converged, a standing team
leader holds its heading; report and render refuse foreign or broken files with a message."""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

import deploy.inprocess
from agents.controller import Observation, SensorModel, decide
from agents.params import Params
from agents.sensing import ray_offsets
from deploy.cli import main
from deploy.report import report
from deploy.runconfig import scenario_params
from deploy.runner import run_scenario
from deploy.scenario import load_scenario, parse_scenario
from deploy.summary import GAP_CUT_OFF, GAP_ENDED_EARLY, GAP_LOST, GAP_UNRECORDED, summarize, timeline
from protocol.messages import Relation, TeamCommand
from recording.metrics import PhaseSpec

CASES = Path(__file__).resolve().parents[1] / "cases"


@pytest.fixture(scope="module")
def fig9(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A recorded in-process fig9 run, 55 s (line, diamond)."""
    scenario = replace(load_scenario("fig9-diamond-column"), duration_s=55.0)
    out = tmp_path_factory.mktemp("fig9") / "fig9.mcap"
    run_scenario(scenario, scenario_params(scenario), out=out)
    return out


def rewrite(
    src: Path, dst: Path, truth: Callable[[dict[str, object]], dict[str, object] | None], until_tick: int | None = None
) -> Path:
    """A finished copy of a recording with each /world/truth record passed through ``truth``
    (None: left out) and, with ``until_tick``, every message logged after that tick's truth left
    out (a recorder that stopped there); everything else as it was."""
    with open(src, "rb") as stream, open(dst, "wb") as sink:
        reader = make_reader(stream)
        summary = reader.get_summary()
        assert summary is not None
        writer = Writer(sink)
        writer.start()
        schemas = {sid: writer.register_schema(s.name, s.encoding, s.data) for sid, s in summary.schemas.items()}
        channels = {
            cid: writer.register_channel(c.topic, c.message_encoding, schemas.get(c.schema_id, 0), dict(c.metadata))
            for cid, c in summary.channels.items()
        }
        for meta in reader.iter_metadata():
            writer.add_metadata(meta.name, dict(meta.metadata))
        stop_ns: int | None = None
        for _, channel, message in reader.iter_messages(log_time_order=False):
            data = message.data
            if stop_ns is not None and message.log_time > stop_ns:
                continue
            if channel.topic == "/world/truth":
                record = truth(json.loads(data))
                if until_tick is not None and json.loads(data)["tick"] == until_tick:
                    stop_ns = message.log_time
                if record is None:
                    continue
                data = json.dumps(record).encode()
            writer.add_message(channels[channel.id], message.log_time, data, message.publish_time)
        writer.finish()
    return dst


def test_the_whole_run_is_complete_and_exits_0(fig9: Path, capsys: pytest.CaptureFixture[str]) -> None:
    summary = report(fig9)
    assert summary["complete"] is True and summary["gaps"] == [] and summary["converged"] is True
    assert main(["report", str(fig9)]) == 0


def test_missing_ticks_make_the_run_incomplete(fig9: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Truths missing for a while (the world's clock in the file has those ticks, so they were
    lost on the way): listed, and exit 3."""
    gap = rewrite(fig9, tmp_path / "gap.mcap", lambda r: None if 100 <= int(r["tick"]) <= 121 else r)  # type: ignore[call-overload]
    summary = report(gap)
    assert summary["complete"] is False and summary["converged"] is False
    assert summary["gaps"] == [
        {"from_tick": 100, "to_tick": 121, "from_s": 5.0, "to_s": 6.05, "ticks": 22, "why": GAP_LOST}
    ]
    assert summary["ticks"] == 1100  # the run's length is still its last tick
    assert main(["report", str(gap)]) == 3
    out = capsys.readouterr().out
    assert "INCOMPLETE: truth missing ticks 100-121 (22 ticks" in out and "converged: NO" in out


def test_a_run_cut_short_is_incomplete(fig9: Path, tmp_path: Path) -> None:
    """A forged run/control end stopped the recorder at tick 644 of 1100: finished file, short run."""
    cut = rewrite(fig9, tmp_path / "cut.mcap", lambda r: r if int(r["tick"]) < 644 else None, until_tick=643)  # type: ignore[call-overload]
    summary = report(cut)
    assert summary["complete"] is False and summary["converged"] is False
    assert summary["recording_finished"] is True
    assert summary["gaps"] == [
        {"from_tick": 644, "to_tick": 1100, "from_s": 32.2, "to_s": 55.0, "ticks": 457, "why": GAP_ENDED_EARLY}
    ]
    assert [p["formation"] for p in summary["phases"]] == ["line", "diamond"]


def test_dead_agents_in_a_cut_recording_are_measured(
    fig9: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The SIGKILLed agent's run: dead from tick 300, recording ends before the last phase
    (this was an IndexError in phases_with_losses)."""

    def kill(record: dict[str, object]) -> dict[str, object] | None:
        tick = int(record["tick"])  # type: ignore[call-overload]
        if tick >= 900:
            return None
        for robot in record["robots"]:  # type: ignore[attr-defined]
            if robot["id"] == 2 and tick >= 300:
                robot["alive"] = False
        return record

    dead = rewrite(fig9, tmp_path / "dead.mcap", kill, until_tick=899)
    summary = report(dead)
    assert summary["complete"] is False
    assert any("2 lost" in p["formation"] for p in summary["phases"])
    assert main(["report", str(dead)]) == 3
    assert main(["render", str(dead), "--out", str(tmp_path / "pictures")]) == 0
    assert (tmp_path / "pictures" / "snapshots.png").is_file()


def test_a_record_without_a_robot_is_measured_not_crashed(fig9: Path, tmp_path: Path) -> None:
    def drop_robot(record: dict[str, object]) -> dict[str, object]:
        if int(record["tick"]) >= 500:  # type: ignore[call-overload]
            record["robots"] = [r for r in record["robots"] if r["id"] != 3]  # type: ignore[attr-defined]
        return record

    summary = report(rewrite(fig9, tmp_path / "three.mcap", drop_robot))
    assert summary["complete"] is True  # every tick is there
    assert summary["converged"] is False  # robot 3's place is unknown from tick 500: never within


def _foreign(path: Path, topic: str, payload: bytes) -> Path:
    with open(path, "wb") as stream:
        writer = Writer(stream)
        writer.start(profile="", library="another tool")
        schema = writer.register_schema("other.Thing", "jsonschema", b"{}")
        channel = writer.register_channel(topic, "json", schema)
        for k in range(3):
            writer.add_message(channel, k, payload, k)
        writer.finish()
    return path


@pytest.mark.parametrize("command", ["report", "render"])
def test_another_tools_files_get_a_message(
    command: str, fig9: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    files = {
        "not this project's": _foreign(tmp_path / "truth.mcap", "/world/truth", b'{"foo": 1}'),
        "holds no /world/truth": _foreign(tmp_path / "other.mcap", "/camera", b"{}"),
        "is not an MCAP file": tmp_path / "text.mcap",
        "no recording at": tmp_path / "missing.mcap",
    }
    (tmp_path / "text.mcap").write_text("hello")
    truncated = tmp_path / "truncated.mcap"
    truncated.write_bytes(fig9.read_bytes()[:200])
    files["holds no /world/truth messages"] = truncated
    for expected, path in files.items():
        assert main([command, str(path), *(["--out", str(tmp_path / "p")] if command == "render" else [])]) == 2
        err = capsys.readouterr().err
        assert err.startswith("formations: ") and expected in err and "Traceback" not in err, (expected, err)


def _run_fig9_55s(monkeypatch: pytest.MonkeyPatch | None) -> dict[str, object]:
    scenario = replace(load_scenario("fig9-diamond-column"), duration_s=55.0)
    if monkeypatch is not None:  # the diamond's command arrives garbled: every agent refuses it
        real = deploy.inprocess.encode

        def garble(message: object) -> bytes:
            return b"\x00garbled" if isinstance(message, TeamCommand) else real(message)  # type: ignore[arg-type]

        monkeypatch.setattr(deploy.inprocess, "encode", garble)
    return run_scenario(scenario, scenario_params(scenario), record=False).summary


def test_a_refused_command_is_not_a_converged_phase(monkeypatch: pytest.MonkeyPatch) -> None:
    good = _run_fig9_55s(None)
    assert [p["command_applied"] for p in good["phases"]] == [True, True]  # type: ignore[index]
    assert good["converged"] is True
    refused = _run_fig9_55s(monkeypatch)
    line, diamond = refused["phases"]  # type: ignore[misc]
    assert line["converged"] and line["command_applied"]
    assert diamond["command_applied"] is False and diamond["converged"] is False
    assert refused["converged"] is False


def test_converged_needs_the_final_error_within_tolerance() -> None:
    """A follower that settles in place for 6 s and then drifts 0.3 m away: settled, not converged."""
    dt, T = 0.05, 400
    poses = np.zeros((T, 2, 3))
    poses[:, 0, 0] = 5.0  # the leader stands at (5, 0), heading 0
    poses[:, 1, 0] = 5.0 - 0.7  # its column follower on its place, D = 0.5 + 0.2
    poses[200:, 1, 1] = np.linspace(0, 0.3, T - 200)
    spec = PhaseSpec(0, "column", (Relation(robot=0), Relation(robot=1, leader=0, kind="column", d=0.5)))
    summary = summarize(poses, [[] for _ in range(T)], [spec], [0.1, 0.1], dt)
    phase = summary["phases"][0]
    assert phase["settling_s"] == 0.0 and phase["final_error_m"] == pytest.approx(0.3)
    assert phase["final_within_tolerance"] is False and phase["converged"] is False
    assert summary["converged"] is False
    poses[200:, 1, 1] = 0.0
    assert summarize(poses, [[] for _ in range(T)], [spec], [0.1, 0.1], dt)["converged"] is True


def test_timeline_lays_rows_by_tick_and_names_every_gap() -> None:
    poses = np.arange(5 * 2 * 3, dtype=float).reshape(5, 2, 3)
    line = timeline([0, 1, 3, 3, 4], poses, [[]] * 5, 2, 0.1, expected_ticks=6, finished=False)
    assert np.isnan(line.poses[2]).all() and np.array_equal(line.poses[3], poses[2])  # first of a repeat
    assert [(g["from_tick"], g["to_tick"], g["why"]) for g in line.gaps] == [
        (2, 2, GAP_UNRECORDED),
        (5, 6, GAP_CUT_OFF),
    ]
    assert timeline([0, 1, 2], poses[:3], [[]] * 3, 2, 0.1, expected_ticks=2).gaps == []


def test_a_standing_team_leader_holds_its_heading() -> None:
    """The column case: the leader arrives and stops; its heading stays (no noise; with C18 once
    it has turned, standing, to the heading it travelled with), the places of its followers with
    it, so a team standing in formation is judged converged, and stays so."""
    text = (
        (CASES / "column-4.toml")
        .read_text()
        .replace("duration_s = 10", "duration_s = 90")
        .replace("at = [18.0, 0.0]", "at = [6.0, 0.0]")
        .replace("converge_within_s = 5", "converge_within_s = 30")
        .replace("seed = 1", "seed = 2")
    )
    scenario = parse_scenario(text)

    def leader_poses(overrides: dict[str, float | bool]) -> tuple[np.ndarray, int]:
        """Robot 0's poses, and the tick it comes within 0.1 m of its target (6, 0)."""
        poses = deploy.inprocess.run_inprocess(scenario, scenario_params(scenario, overrides=overrides)).truth.poses()
        return poses[:, 0], int(np.argmax(np.hypot(poses[:, 0, 0] - 6.0, poses[:, 0, 1]) < 0.1))

    # C18 off: the heading it arrived with, unchanged to the last digit
    poses, arrived = leader_poses({"c18_travel_heading": False})
    assert 0 < arrived < len(poses) - 400, "the leader reaches its target with a minute to stand"
    assert np.all(poses[arrived + 1 :, 2] == poses[arrived + 1, 2]), "the standing leader turned"
    # C18 on: it turns to its travel heading (the target lies along +x) and then stands still
    poses, arrived = leader_poses({})
    assert 0 < arrived < len(poses) - 800, "the leader reaches its target with 40 s to stand"
    last_20_s = poses[-400:, 2]
    assert np.ptp(last_20_s) < 1e-6, "the standing leader's heading wanders (noise)"
    assert abs(last_20_s[-1]) < math.radians(1.0), "it stands facing the way it came"
    summary = run_scenario(scenario, scenario_params(scenario), record=False).summary
    phase = summary["phases"][0]
    assert phase["converged"] and phase["final_within_tolerance"], phase
    assert phase["max_error_after_settle_m"] <= 0.1 * 0.7 + 1e-9
    assert summary["converged"] is True


def test_decide_adds_no_heading_noise_to_a_leader_at_its_target() -> None:
    p = Params()
    spec = load_scenario("fig9-diamond-column").sensors
    sensors = SensorModel(np.asarray(spec.zeta), spec.sector_width, spec.range_m, ray_offsets(spec))
    at_target = Observation(6.0, 0.0, 0.3, 0.0, 0.1, np.full(11, 0.8), (6.05, 0.0), None)
    moving = Observation(6.0, 0.0, 0.3, 0.0, 0.1, np.full(11, 0.8), (8.0, 0.0), None)
    leader = Relation(robot=0)
    assert decide(at_target, leader, sensors, p, 3.0, 0.0).omega == 0.0
    assert decide(moving, leader, sensors, p, 3.0, 0.0).omega != decide(moving, leader, sensors, p, 0.0, 0.0).omega
    assert not math.isnan(decide(moving, leader, sensors, p, 3.0, 0.0).omega)
