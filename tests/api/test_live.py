"""A run driven from the API (deploy/live.py): lockstep actions equal the scheduled ones, bit for bit."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

import formations
from deploy.live_actions import formation_relations
from recording.reader import RecordedMessage, iter_messages, read_recording
from tests.deploy.test_faults import _events

COLUMN = [{"at_s": 0, "formation": "column", "converge_within_s": 30}]


def _column(duration_s: float = 8.0) -> formations.Scenario:
    return formations.load("fig9-diamond-column", duration_s=duration_s, start_formation="column", phases=COLUMN)


@pytest.mark.multiprocess
def test_a_live_kill_and_switch_give_the_truth_of_the_same_actions_in_the_file(tmp_path: Path) -> None:
    scenario = _column()
    with formations.start(scenario, mode="lockstep", out=tmp_path / "live.mcap") as run:
        assert run.step(0) == 0 and run.truth() is None  # held before tick 0
        assert run.step(40) == 40 and run.tick == 40
        truth = run.truth()
        assert truth is not None and truth.tick == 38  # tick 39 began: it sent the truth of tick 38
        killed_at = run.kill(0)
        assert run.wait_until(3.0) == 60
        switched_at = run.switch("line")
    assert (killed_at, switched_at) == (2.0, 3.05)
    live = run.result
    assert live.complete and not live.alive[-1, 0] and live.alive[-1, 1:].all()
    scheduled = scenario.with_(
        phases=[*COLUMN, {"at_s": switched_at, "formation": "line"}],
        process_faults=[{"robot": 0, "at_s": killed_at, "action": "kill"}],
    )
    formations.run(scheduled, mode="lockstep", out=tmp_path / "scheduled.mcap")
    a, b = read_recording(tmp_path / "live.mcap"), read_recording(tmp_path / "scheduled.mcap")
    assert len(a.truths) == scenario.ticks + 1
    assert a.truths == b.truths  # every pose, contact and command of every tick, bit for bit
    untouched = formations.run(scenario, mode="inprocess", record=False)
    assert (untouched.poses != live.poses).any()  # the actions changed the run
    texts = [text for _, _, text in _events(tmp_path / "live.mcap")]
    assert any("live: kill robot 0 at t = 2 s" in t for t in texts)
    assert any("killed agent 0" in t for t in texts) and any("formation switch to line" in t for t in texts)
    assert [r.formation for r in a.architectures] == ["column", "line"]  # the replay shows the switch
    assert live.error[-1] == pytest.approx(formations.open(tmp_path / "scheduled.mcap").error[-1], abs=0)


@pytest.mark.multiprocess
def test_live_process_actions_target_and_refusals(tmp_path: Path) -> None:
    with formations.start(_column(4.0), mode="lockstep", out=tmp_path / "live.mcap") as run:
        run.step(10)
        assert run.freeze(2) == 0.5
        with pytest.raises(formations.SupervisorError, match="no robot 9"):
            run.kill(9)
        with pytest.raises(formations.ScenarioError, match="unknown formation"):
            run.switch("blob")
        with pytest.raises(formations.SupervisorError, match="outside the arena"):
            run.move_target(1000.0, 0.0)
        run.step(10)
        assert run.resume(2) == 1.0
        assert run.move_target(10.0, 2.0) == 1.05
        run.step(10)
        assert run.restart(3) == 1.5
        run.step(20)
        assert run.switch("line", robots=[1, 2, 3, 0]) == 2.55
        with pytest.raises(RuntimeError, match="has not finished"):
            _ = run.result
    assert run.result.complete and run.result.alive[-1].all()
    texts = [text for _, _, text in _events(tmp_path / "live.mcap")]
    for line in ("froze agent 2", "resumed agent 2", "target moved to (10.00, 2.00)", "restarted agent 3"):
        assert any(line in t for t in texts), (line, texts)
    last = read_recording(tmp_path / "live.mcap").architectures[-1]
    assert {r.id: r.leader for r in last.robots} == {1: None, 2: 1, 3: 2, 0: 3}


@pytest.mark.multiprocess
def test_a_realtime_run_takes_live_actions_on_its_own_clock(tmp_path: Path) -> None:
    with formations.start(_column(3.0), mode="realtime", out=tmp_path / "rt.mcap", speed=2.0) as run:
        with pytest.raises(RuntimeError, match="lockstep"):
            run.step(1)
        run.wait_until(1.0)
        assert run.tick >= 20
        at = run.switch("line")
        assert at >= 1.05
    assert run.result.complete
    assert [r.formation for r in read_recording(tmp_path / "rt.mcap").architectures] == ["column", "line"]


@pytest.mark.multiprocess
def test_an_error_in_the_block_stops_the_run_and_leaves_a_readable_recording(tmp_path: Path) -> None:
    run = formations.start(_column(4.0), mode="lockstep", out=tmp_path / "stopped.mcap")
    with pytest.raises(KeyError), run:
        assert (run.ticks, run.t_s) == (80, 0.0)
        run.step(30)
        assert run.t_s == 1.5
        children = [c.process for c in run.supervisor.children]
        raise KeyError("the script failed")
    assert all(p.poll() is not None for p in children)  # every process stopped
    assert not (tmp_path / "stopped.mcap.run.json").exists()
    stopped = formations.open(tmp_path / "stopped.mcap")
    assert not stopped.complete and 20 <= len(stopped.t) <= 31
    with pytest.raises(RuntimeError, match="has not finished"):
        _ = run.result


@pytest.mark.multiprocess
def test_finish_runs_to_the_end_and_measures(tmp_path: Path) -> None:
    with formations.start(_column(2.0), mode="lockstep", out=tmp_path / "done.mcap") as run:
        run.step(10)
        result = run.finish()
        assert run.finish() is result  # once
    assert result is run.result and result.complete and result.robots == 4
    assert result.summary["ticks"] == 40 and result.converged == result.summary["converged"]
    assert result.recording == tmp_path / "done.mcap" and result.phases[0]["formation"] == "column"


def test_an_inprocess_live_switch_and_target_equal_the_same_phases_in_the_file(tmp_path: Path) -> None:
    scenario = _column(4.0)
    with formations.start(scenario, mode="inprocess", out=tmp_path / "live.mcap") as run:
        assert run.step(20) == 20 and run.t_s == 1.0
        truth = run.truth()
        assert truth is not None and truth.tick == 18
        switched_at = run.switch("line")
        run.step(10)
        moved_at = run.move_target(20.0, 3.0)
        with pytest.raises(formations.SupervisorError, match="for separate processes"):
            run.freeze(1)
    assert (switched_at, moved_at) == (1.05, 1.55) and run.result.complete
    scheduled = scenario.with_(
        phases=[*COLUMN, {"at_s": switched_at, "formation": "line"}, {"at_s": moved_at, "target": [20.0, 3.0]}]
    )
    formations.run(scheduled, out=tmp_path / "scheduled.mcap")
    a, b = read_recording(tmp_path / "live.mcap"), read_recording(tmp_path / "scheduled.mcap")
    assert len(a.truths) == scenario.ticks + 1 and a.truths == b.truths


def test_a_switch_of_some_robots_leaves_the_others_relations_in_the_recorded_architecture(tmp_path: Path) -> None:
    with formations.start(_column(3.0), mode="inprocess", out=tmp_path / "live.mcap") as run:
        run.step(10)
        run.switch("line", robots=[0, 1, 2])  # robot 3 is not named: it keeps following robot 2
    column, line = read_recording(tmp_path / "live.mcap").architectures
    assert line.formation == "line" and [r.id for r in line.robots] == [0, 1, 2, 3]
    assert [r.relation for r in line.robots[1:3]] == ["line", "line"]
    assert line.robots[3] == column.robots[3] and column.robots[3].leader == 2


@pytest.mark.multiprocess
def test_an_inprocess_live_kill_equals_the_same_kill_in_a_lockstep_file(tmp_path: Path) -> None:
    scenario = _column()
    with formations.start(scenario, mode="inprocess", out=tmp_path / "live.mcap") as run:
        run.step(40)
        killed_at = run.kill(0)
        run.wait_until(3.0)
        switched_at = run.switch("line")
    scheduled = scenario.with_(
        phases=[*COLUMN, {"at_s": switched_at, "formation": "line"}],
        process_faults=[{"robot": 0, "at_s": killed_at, "action": "kill"}],
    )
    formations.run(scheduled, mode="lockstep", out=tmp_path / "lockstep.mcap")
    a, b = read_recording(tmp_path / "live.mcap"), read_recording(tmp_path / "lockstep.mcap")
    assert not a.truths[-1].robots[0].alive and a.truths == b.truths


def _leaders(path: Path) -> dict[int, list[tuple[int, int | None]]]:
    """Each robot's (tick, leader it followed) from its recorded diagnostics (None: it led)."""
    out: dict[int, list[tuple[int, int | None]]] = {}
    for m in iter_messages(path):
        if isinstance(m, RecordedMessage) and m.topic.startswith("/robot/") and m.topic.endswith("/diag"):
            diag = json.loads(m.data)
            out.setdefault(diag["robot"], []).append((diag["tick"], diag.get("leader")))
    return out


def _leader_at(leaders: list[tuple[int, int | None]], tick: int) -> int | None:
    """The leader followed at the last diagnostic before ``tick``."""
    return [leader for t, leader in leaders if t < tick][-1]


@pytest.mark.multiprocess
def test_a_live_leader_kill_and_reassigning_switch_equal_the_file_lockstep_and_inprocess(tmp_path: Path) -> None:
    """The column's leader killed, then a line in which robots 2 and 3 follow others than before:
    the followers really change leader, and the truth equals the file's, bit for bit."""
    scenario = _column(8.0)
    at: dict[str, tuple[float, float]] = {}
    for mode in ("lockstep", "inprocess"):
        with formations.start(scenario, mode=mode, out=tmp_path / f"live-{mode}.mcap") as run:
            run.step(40)
            killed_at = run.kill(0)
            run.wait_until(4.0)
            switched_at = run.switch("line", robots=[1, 3, 2, 0])
        at[mode] = (killed_at, switched_at)
    assert at["lockstep"] == at["inprocess"] == (2.0, 4.05)
    killed_at, switched_at = at["lockstep"]
    tables = [  # the switch's relations written out as a [[phase]]'s relations tables
        {"robot": r.robot, "d": r.d, "side": r.side}
        | ({} if r.leader is None else {"leader": r.leader, "kind": r.kind})
        for r in formation_relations("line", [1, 3, 2, 0], scenario.robots[0].radius)
    ]
    assert {t["robot"]: t.get("leader") for t in tables} == {1: None, 3: 1, 2: 3, 0: 2}
    scheduled = scenario.with_(
        phases=[*COLUMN, {"at_s": switched_at, "formation": "line", "relations": tables}],
        process_faults=[{"robot": 0, "at_s": killed_at, "action": "kill"}],
    )
    formations.run(scheduled, mode="lockstep", out=tmp_path / "file-lockstep.mcap")
    # (an in-process run of the file leaves its [[process_fault]] out: it is for separate processes)
    truths = {name: read_recording(tmp_path / f"{name}.mcap").truths for name in ("live-lockstep", "live-inprocess")}
    truths["file-lockstep"] = read_recording(tmp_path / "file-lockstep.mcap").truths
    assert len(truths["live-lockstep"]) == scenario.ticks + 1
    assert truths["live-lockstep"] == truths["file-lockstep"]  # every pose, contact and command, bit for bit
    assert truths["live-inprocess"] == truths["file-lockstep"]
    kill_tick, switch_tick = scenario.tick_of(killed_at), scenario.tick_of(switched_at)
    for name in ("live-lockstep", "live-inprocess"):
        leaders = _leaders(tmp_path / f"{name}.mcap")
        # before the kill: the column 0 <- 1 <- 2 <- 3
        assert [_leader_at(leaders[r], kill_tick) for r in (1, 2, 3)] == [0, 1, 2], name
        # after the kill, before the switch: robot 1 leads the survivors (the loss policy)
        assert [_leader_at(leaders[r], switch_tick) for r in (1, 2, 3)] == [None, 1, 2], name
        # after the switch: the line 1 <- 3 <- 2
        assert [leaders[r][-1][1] for r in (1, 2, 3)] == [None, 3, 1], name
        assert leaders[3][-1][0] == scenario.ticks  # the last diagnostic is the run's last tick
    assert not truths["live-lockstep"][-1].robots[0].alive
