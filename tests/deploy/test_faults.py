"""Fault injection: link faults reproducible to the bit, leader loss, killed/frozen/restarted agents."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import msgspec
import numpy as np
import pytest

from deploy.runconfig import scenario_params
from deploy.runner import run_scenario
from deploy.scenario import Scenario, load_scenario
from deploy.supervisor import run_distributed
from protocol.faults import FaultRule
from protocol.messages import Diag
from recording.reader import RecordedMessage, iter_messages, read_recording

CASES = Path(__file__).parent.parent / "cases"


def _case(name: str) -> Scenario:
    path = CASES / f"{name}.toml"
    return load_scenario(str(path) if path.is_file() else name)


def _diags(path: Path, robot: int) -> list[Diag]:
    decoder = msgspec.json.Decoder(Diag)
    return sorted(
        (
            decoder.decode(m.data)
            for m in iter_messages(path)
            if isinstance(m, RecordedMessage) and m.topic == f"/robot/{robot}/diag"
        ),
        key=lambda d: d.tick,
    )


def _events(path: Path) -> list[tuple[float, int, str]]:
    """(sim time, wall clock ns, text) of every /events line (decoded from protobuf); the wall
    clock is the ``wall_ns`` of the same event on its JSON channel (0 for the recorder's own
    lines, the fault marks and the switches, which have none)."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    out = []
    walls: dict[str, list[int]] = {}
    cls = None
    for m in iter_messages(path):
        if isinstance(m, RecordedMessage) and m.topic.endswith("/event"):
            event = json.loads(m.data)
            walls.setdefault(event["text"], []).append(event["wall_ns"])
        if isinstance(m, RecordedMessage) and m.topic == "/events":
            if cls is None:
                assert m.schema is not None
                files = descriptor_pb2.FileDescriptorSet.FromString(m.schema.data)
                pool = descriptor_pool.DescriptorPool()
                for f in files.file:
                    pool.Add(f)
                cls = message_factory.GetMessageClass(pool.FindMessageTypeByName("foxglove.Log"))
            log = cls.FromString(m.data)
            wall = walls[log.message].pop(0) if walls.get(log.message) else 0
            out.append((0.0, wall, log.message, m.log_time))
    start = min(e[3] for e in out)
    return [((e[3] - start) / 1e9, e[1], e[2]) for e in out]


ALL_FAULTS = (
    FaultRule(
        drop=0.2,
        latency=2,
        jitter=1,
        burst_enter=0.03,
        burst_exit=0.3,
        duplicate=0.1,
        reorder=0.1,
        from_s=5.0,
        until_s=45.0,
    ),
)


@pytest.mark.multiprocess
def test_faults_give_the_same_truth_in_process_and_distributed(tmp_path: Path) -> None:
    scenario = replace(_case("fig9-diamond-column"), duration_s=50, faults=ALL_FAULTS)
    params = scenario_params(scenario)
    live = run_scenario(scenario, params, out=tmp_path / "a.mcap")
    run_distributed(scenario, params, mode="lockstep", out=tmp_path / "b.mcap")
    a, b = read_recording(tmp_path / "a.mcap"), read_recording(tmp_path / "b.mcap")
    assert a.truths == b.truths
    links = live.summary["links"]
    for kind in ("dropped", "delayed", "duplicated", "reordered"):
        assert links[kind] > 0, links
    # and the faults did something: the same run without them differs
    clean = run_scenario(replace(scenario, faults=()), params, out=tmp_path / "c.mcap")
    assert read_recording(tmp_path / "c.mcap").truths != a.truths
    assert clean.summary["links"]["dropped"] == 0


def test_a_fully_dropped_leader_link_applies_the_policy(tmp_path: Path) -> None:
    cut = (FaultRule(sender="0", receiver="1", drop=1.0, from_s=10.0),)
    scenario = replace(_case("c1-column-pair"), faults=cut)
    run_scenario(scenario, scenario_params(scenario), out=tmp_path / "cut.mcap")
    diags = _diags(tmp_path / "cut.mcap", 1)
    before = [d for d in diags if d.t_s < 10.0]
    after = [d for d in diags if d.t_s >= 11.05]  # 10 s + leader_timeout_s (1 s) + a tick
    assert all(d.leader == 0 and d.dropped == 0 for d in before)
    # it never hears its (team) leader again: it leads the team to the target itself
    assert after and all(d.leader is None and d.regime in ("leader", "obstacle") for d in after)
    assert after[-1].dropped >= len(after) and after[-1].leader_losses == 1
    assert all(d.leader_age >= 0 for d in diags)

    stop = scenario_params(scenario).with_overrides({"reattach_on_leader_loss": False})
    run_scenario(scenario, stop, out=tmp_path / "stop.mcap")
    stopped = [d for d in _diags(tmp_path / "stop.mcap", 1) if d.t_s >= 11.05]
    assert all(d.v_d == 0.0 for d in stopped)
    assert stopped[-1].v < 1e-6  # it stopped safely


def test_latency_compensation_reduces_the_error(tmp_path: Path) -> None:
    lag = (FaultRule(latency=10),)  # half a second on every link
    scenario = replace(_case("c5-oblique-pair"), faults=lag)
    errors = {}
    for compensate in (False, True):
        params = scenario_params(scenario).with_overrides({"compensate_latency": compensate})
        result = run_scenario(scenario, params, record=False)
        errors[compensate] = result.summary["phases"][0]["final_error_m"]
        assert result.summary["links"]["delayed"] > 1000
    # a follower 0.5 s behind its leader's news sits ~v_j * 0.5 = 0.1 m back; extrapolation fixes it
    assert errors[False] > 0.07 and errors[True] < 0.5 * errors[False]


def _place_error(poses: np.ndarray, follower: int, leader: int, D: float = 0.7) -> float:
    """Distance of ``follower`` from its column place behind ``leader`` at the last tick."""
    x, y, phi = poses[-1, leader]
    place = np.array([x - D * math.cos(phi), y - D * math.sin(phi)])
    return float(np.hypot(*(poses[-1, follower, :2] - place)))


@pytest.mark.multiprocess
def test_a_killed_leader_is_detected_and_the_team_reforms(tmp_path: Path) -> None:
    scenario = _case("column-kill")
    result = run_distributed(scenario, scenario_params(scenario), out=tmp_path / "kill.mcap")
    events = _events(tmp_path / "kill.mcap")
    killed = next(t for t, _, text in events if text.startswith("killed agent 1"))
    switch = next(d for d in _diags(tmp_path / "kill.mcap", 2) if d.leader != 1)
    assert switch.leader == 0
    assert killed <= switch.t_s <= killed + 1.0, (killed, switch.t_s)
    poses = read_recording(tmp_path / "kill.mcap").poses()
    assert _place_error(poses, 2, 0) < 0.07 and _place_error(poses, 3, 2) < 0.07
    assert result.summary["collisions"] == 0
    # the measures see the team it became: 0-2-3 from the loss on, and that column converged
    parts = result.summary["phases"]
    assert [(p["formation"], p["lost"]) for p in parts] == [("column", []), ("column, 1 lost", [1])]
    assert parts[1]["converged"] and parts[1]["final_error_m"] < 0.07 and result.summary["converged"]


@pytest.mark.multiprocess
def test_a_frozen_agent_is_seen_within_a_second_and_the_team_recovers(tmp_path: Path) -> None:
    scenario = _case("column-freeze")
    result = run_distributed(scenario, scenario_params(scenario), out=tmp_path / "freeze.mcap")
    events = _events(tmp_path / "freeze.mcap")
    frozen = next(wall for _, wall, text in events if text.startswith("froze agent 1"))
    gone = next(wall for _, wall, text in events if text == "robot 1 is gone")
    assert 0 < (gone - frozen) / 1e9 < 2.0  # the 1 s liveliness lease, plus delivery
    diags = _diags(tmp_path / "freeze.mcap", 2)
    assert any(d.leader == 0 for d in diags if 15 <= d.t_s <= 25)  # the policy applied
    assert diags[-1].leader == 1  # and it returned to its leader after SIGCONT
    # the last part of the run: robot 1 back (the parts before it, with robot 1 lost, pass);
    # "column" or "column, all back", as robot 1 is seen again at or after the phase's start
    back = result.summary["phases"][-1]
    assert back["formation"].startswith("column") and back["lost"] == [], back
    assert back["converged"] and back["on_time"] and result.summary["converged"], back


@pytest.mark.multiprocess
def test_a_restarted_agent_rejoins_and_the_team_reconverges(tmp_path: Path) -> None:
    scenario = _case("column-restart")
    result = run_distributed(scenario, scenario_params(scenario), out=tmp_path / "restart.mcap")
    texts = [text for _, _, text in _events(tmp_path / "restart.mcap")]
    assert any(t.startswith("restarted agent 1") for t in texts)
    assert texts.count("robot 1 appeared") >= 1
    rejoined = [d for d in _diags(tmp_path / "restart.mcap", 1) if d.t_s > 25]
    assert rejoined and rejoined[-1].leader == 0
    back = result.summary["phases"][-1]  # the last part: the restarted robot 1 rejoined
    assert back["formation"].startswith("column") and back["lost"] == [], back
    assert back["converged"] and back["on_time"] and result.summary["converged"], back
    assert result.summary["collisions"] == 0


def test_fault_rules_are_validated() -> None:
    with pytest.raises(ValueError, match="probability"):
        FaultRule(drop=1.5)
    with pytest.raises(ValueError, match="finite"):
        FaultRule(latency=math.inf)
    with pytest.raises(ValueError, match="before"):
        FaultRule(from_s=5, until_s=5)
    assert json.loads(msgspec.json.encode(FaultRule()))["until_s"] == 1e12


@pytest.mark.multiprocess
def test_realtime_faults_are_in_milliseconds(tmp_path: Path) -> None:
    """Realtime at 4x (a tick is 12.5 ms of wall time): 200 ms of link latency makes the
    leader state a follower uses about 16 ticks old; drops are counted too."""
    lag = (FaultRule(latency=200.0, drop=0.2),)
    scenario = replace(_case("c1-column-pair"), duration_s=30, faults=lag)
    run_distributed(
        scenario,
        scenario_params(scenario),
        mode="realtime",
        out=tmp_path / "rt.mcap",
        extra_args={"world": ["--speed", "4"]},
    )
    diags = [d for d in _diags(tmp_path / "rt.mcap", 1) if d.t_s > 5]
    ages = sorted(d.leader_age for d in diags)
    assert 10 <= ages[len(ages) // 2] <= 30, ages[len(ages) // 2]
    assert diags[-1].delayed > 100 and diags[-1].dropped > 50


def test_the_policy_is_logged_and_undone_when_the_leader_is_heard_again(tmp_path: Path) -> None:
    cut = (FaultRule(sender="0", receiver="1", drop=1.0, from_s=10.0, until_s=20.0),)
    scenario = replace(_case("c1-column-pair"), faults=cut)
    result = run_scenario(scenario, scenario_params(scenario), out=tmp_path / "cut.mcap")
    events = [
        json.loads(m.data)
        for m in iter_messages(tmp_path / "cut.mcap")
        if isinstance(m, RecordedMessage) and m.topic == "/robot/1/event"
    ]
    assert [(round(e["t_s"], 2), e["source"]) for e in events] == [(10.95, "robot 1"), (20.0, "robot 1")]
    assert "leads the team" in events[0]["text"] and "back to its leader 0" in events[1]["text"]
    texts = [text for _, _, text in _events(tmp_path / "cut.mcap")]
    assert any("leads the team" in t for t in texts)  # the same lines on /events for Foxglove
    assert [d.leader for d in _diags(tmp_path / "cut.mcap", 1)][-1] == 0
    assert result.summary["phases"][0]["final_error_m"] < 0.07  # back in formation
