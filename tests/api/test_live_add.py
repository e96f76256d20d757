"""``run.add_robot``: a robot that is not in the scenario joins a running team (in-process, and
lockstep with one OS process per robot, secure) and takes part in the next switch."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

import formations
from deploy.live_actions import formation_relations
from protocol.messages import Truth
from recording.metrics import PhaseSpec, reference_errors
from recording.reader import read_recording
from tests.api.test_ctl import _ctl
from tests.deploy.test_faults import _events

COLUMN = [{"at_s": 0, "formation": "column", "converge_within_s": 30}]
CONVERGED_M = 0.1
"""E(t) of the line of five below this ..."""
WITHIN_S = 52.0
"""... from at most this long after the switch to the run's end (measured: 46.4 s, E(t) 0.054 m
at the end; a line of five forms while the team drives on)."""


def _joined_run(out: Path, mode: str = "inprocess") -> tuple[int, float]:
    scenario = formations.load("fig9-diamond-column", duration_s=60.0, start_formation="column", phases=COLUMN)
    with formations.start(scenario, mode=mode, out=out) as run:
        run.step(20)
        truth = run.truth()
        assert truth is not None and truth.tick == 18  # the hold before tick 20: tick 19's truth is pending
        last = truth.robots[3]  # behind the column's last robot, as it heads
        x, y = last.x - 0.8 * math.cos(last.phi), last.y - 0.8 * math.sin(last.phi)
        with pytest.raises(formations.SupervisorError, match="overlaps robot 3"):
            run.add_robot(last.x, last.y)
        with pytest.raises(formations.SupervisorError, match="outside the arena"):
            run.add_robot(100.0, 0.0)
        robot = run.add_robot(x, y, math.degrees(last.phi))
        run.wait_until(5.0)
        switched_at = run.switch("line", robots=[0, 1, 2, 3, robot])
    assert run.result.complete and run.result.summary["collisions"] == 0
    return robot, switched_at


def _check_joined(out: Path, mode: str) -> list[Truth]:
    """Robot 4 joins at t = 1 s, the switch to a line of five at t = 5.05 s; the line converges."""
    robot, switched_at = _joined_run(out, mode)
    assert (robot, switched_at) == (4, 5.05)
    recording = read_recording(out)
    truths = recording.truths
    assert [len(t.robots) for t in truths[19:21]] == [4, 5]  # its body from the tick the run held at
    assert truths[20].robots[4].v == 0.0 and truths[-1].robots[4].alive
    line = recording.architectures[-1]
    assert {r.id: r.leader for r in line.robots} == {0: None, 1: 0, 2: 1, 3: 2, 4: 3}
    start = round(switched_at / 0.05)
    poses = np.array([[(r.x, r.y, r.phi) for r in sorted(t.robots, key=lambda r: r.id)] for t in truths[start:]])
    relations = formation_relations("line", [0, 1, 2, 3, 4], 0.1)
    error = reference_errors(
        [PhaseSpec(start_tick=0, formation="line", relations=relations)], poses, np.full(5, 0.1), 0.05
    )
    above = np.flatnonzero(error >= CONVERGED_M)
    settled_s = (above[-1] + 1) * 0.05 if len(above) else 0.0
    assert settled_s <= WITHIN_S, (
        f"E(t) of the line of five stays below {CONVERGED_M} m only {settled_s:.2f} s after the switch"
    )
    assert error[0] > 0.5  # it had to form
    texts = [text for _, _, text in _events(out)]
    assert any("live: robot 4 joins at (" in t and "following robot 3 (column, d = 0.5 m)" in t for t in texts), texts
    return truths


def test_an_added_robot_takes_part_in_the_next_switch_and_the_team_converges(tmp_path: Path) -> None:
    truths = _check_joined(tmp_path / "a.mcap", "inprocess")
    # deterministic: the same actions give the same truth, bit for bit
    _joined_run(tmp_path / "b.mcap")
    assert read_recording(tmp_path / "b.mcap").truths == truths


@pytest.mark.multiprocess
def test_an_added_robot_joins_a_distributed_lockstep_run_deterministically(tmp_path: Path) -> None:
    """One OS process per robot over Zenoh, secure: robot 4's identity and access-control rules
    are the run's first spare; its process starts at the hold; the line of five converges, and
    two runs give the same truth, bit for bit."""
    truths = _check_joined(tmp_path / "a.mcap", "lockstep")
    _joined_run(tmp_path / "b.mcap", "lockstep")
    assert read_recording(tmp_path / "b.mcap").truths == truths


@pytest.mark.multiprocess
def test_add_robot_beyond_the_spare_ids_is_refused(tmp_path: Path) -> None:
    scenario = formations.load("fig9-diamond-column", duration_s=1.0)
    with formations.start(scenario, mode="lockstep", out=tmp_path / "d.mcap", spare_robots=0) as run:
        run.step(2)
        with pytest.raises(formations.SupervisorError, match="no spare robot id left: start the run with a larger"):
            run.add_robot(-3.0, 0.0)
    assert run.result.complete
    assert {len(t.robots) for t in read_recording(tmp_path / "d.mcap").truths} == {4}


@pytest.mark.multiprocess
def test_ctl_adds_a_robot_to_a_driven_lockstep_run(tmp_path: Path) -> None:
    scenario = formations.load("fig9-diamond-column", duration_s=1.0)
    out = tmp_path / "c.mcap"
    with formations.start(scenario, mode="lockstep", out=out, spare_robots=1) as run:
        run.step(2)
        done = _ctl(str(out), "add", "-3", "0", "--heading", "90", "--follows", "0")
        assert done.returncode == 0 and done.stdout.startswith("add robot 4 at (-3, 0): at t = 0.1"), done.stderr
        again = _ctl(str(out), "add", "-3", "1")
        assert again.returncode != 0 and "no spare robot id left" in again.stderr, again.stderr
        run.step(3)
    truths = read_recording(out).truths
    assert [len(t.robots) for t in truths[1:3]] == [4, 5]
    joined = truths[2].robots[4]
    assert (joined.id, joined.x, joined.y, joined.phi) == (4, -3.0, 0.0, math.radians(90))
    assert truths[-1].robots[4].alive
    texts = [text for _, _, text in _events(out)]
    assert any("live: robot 4 joins at (-3, 0), following robot 0 (column, d = 0.5 m)" in t for t in texts), texts
