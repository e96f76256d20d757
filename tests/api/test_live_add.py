"""``run.add_robot``: a robot that is not in the scenario joins a running team (in-process, and
lockstep with one OS process per robot, secure) and takes part in the next switch."""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

import formations
from deploy.live import LiveRun
from deploy.live_actions import formation_relations
from protocol.messages import Truth
from recording.metrics import PhaseSpec, follower_errors, reference_errors, reference_headings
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
        # clear of robot 3 where it is at the hold, not where the latest truth (tick 18) has it:
        # refused in both modes (the spot is checked against that truth in-process too)
        assert last.v * 2 * 0.05 > 0.002  # it moves on by more than the overlap
        close = (last.x - 0.199 * math.cos(last.phi), last.y - 0.199 * math.sin(last.phi))
        with pytest.raises(formations.SupervisorError, match="overlaps robot 3"):
            run.add_robot(*close)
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


def _channels(path: Path) -> dict[int, set[str]]:
    """Each robot's channels in the MCAP, by the topic's last part (sense, cmd, state, diag)."""
    robots: dict[int, set[str]] = {}
    with path.open("rb") as stream:
        for channel in make_reader(stream).get_summary().channels.values():  # type: ignore[union-attr]
            parts = channel.topic.split("/")
            if len(parts) == 4 and parts[1] == "robot":
                robots.setdefault(int(parts[2]), set()).add(parts[3])
    return robots


def test_an_added_robot_takes_part_in_the_next_switch_and_the_team_converges(tmp_path: Path) -> None:
    truths = _check_joined(tmp_path / "a.mcap", "inprocess")
    # deterministic: the same actions give the same truth, bit for bit
    _joined_run(tmp_path / "b.mcap")
    assert read_recording(tmp_path / "b.mcap").truths == truths


def test_an_added_robot_has_the_channels_and_arrays_of_a_scenario_robot(tmp_path: Path) -> None:
    """In-process: robot 4 joins at tick 20; the MCAP has its sense, cmd, state and diag channels
    as robot 0's, and the result's arrays have it: NaN and not alive before it joins."""
    out = tmp_path / "a.mcap"
    robot, _ = _joined_run(out)
    channels = _channels(out)
    assert channels[robot] == channels[0] == {"sense", "cmd", "state", "diag"}
    result = formations.open(out)
    assert result.poses.shape == (1201, 5, 3) and result.alive.shape == (1201, 5) and result.robots == 5
    assert np.isnan(result.poses[:20, 4]).all() and not result.alive[:20, 4].any()
    assert result.alive[20:, 4].all() and not np.isnan(result.poses[20:, 4]).any()
    truths = read_recording(out).truths
    assert tuple(result.poses[20, 4]) == (truths[20].robots[4].x, truths[20].robots[4].y, truths[20].robots[4].phi)
    # E(t) measures robot 4 too: in its column behind robot 3 from tick 20, in the line after
    line = formation_relations("line", [0, 1, 2, 3, 4], 0.1)
    start = round(5.05 / 0.05)
    errors, _ = follower_errors(result.poses, reference_headings(result.poses[:, :, 2], 0.05), line, np.full(5, 0.1))
    assert np.array_equal(result.error[start:], np.nanmax(errors[start:], axis=1))
    assert (np.nanargmax(errors[start:], axis=1) == 4).any()  # robot 4's error is E(t) at some tick
    frame = result.dataframe()
    assert len(frame) == 1201 * 5 and frame[frame.robot == 4].x.isna().sum() == 20


@pytest.mark.multiprocess
def test_an_added_robot_joins_a_distributed_lockstep_run_as_in_process(tmp_path: Path) -> None:
    """One OS process per robot over Zenoh, secure: robot 4's identity and access-control rules
    are the run's first spare; its process starts at the hold; the line of five converges; the
    truth is the in-process run's, bit for bit, every tick: before the hold, the hold's tick (its
    body at rest at the spot) and every tick after (the spot is checked against the same truth
    in both, that of tick 18, two ticks before the hold)."""
    truths = _check_joined(tmp_path / "a.mcap", "lockstep")
    _joined_run(tmp_path / "b.mcap", "inprocess")
    reference = read_recording(tmp_path / "b.mcap").truths
    assert len(truths) == len(reference) == 1201
    assert truths[:20] == reference[:20] and truths[20] == reference[20] and truths[21:] == reference[21:]
    assert _channels(tmp_path / "a.mcap")[4] == _channels(tmp_path / "b.mcap")[4]


REALTIME_CONVERGED_M = 0.1
"""The column of four: E(t) below this ..."""
CLOSING_M_S = 0.1
"""... within 10 s plus the time to close the added robot's gap at this speed (its v_max 0.3 m/s
against the team's 0.2 m/s) from its first move: measured 20 s for a 2.09 m gap, at speed 4."""


def _gap(truth: Truth, robot: int, leader: int, centre_m: float) -> float:
    """How far ``robot`` is from its column place behind ``leader`` (``centre_m`` between centres)."""
    ahead, me = truth.robots[leader], truth.robots[robot]
    return math.hypot(me.x - ahead.x + centre_m * math.cos(ahead.phi), me.y - ahead.y + centre_m * math.sin(ahead.phi))


@pytest.mark.multiprocess
def test_an_added_robot_joins_a_realtime_run_and_the_column_forms(tmp_path: Path) -> None:
    """Realtime at speed 4 (secure, the router): a column of three driving on; robot 3 added
    beside its place at t = 1 s, the clock going on while its agent starts; the switch to a
    column of four names it; from its first move the column forms within the stated time. The
    waits are on the sim clock and the run is stopped once its time is up (an agent's start-up
    under load takes seconds of wall time, so a fixed run length would race it)."""
    scenario = formations.load(
        "fig9-diamond-column", robots=3, duration_s=600.0, start_formation="column", phases=COLUMN
    )
    out = tmp_path / "rt.mcap"
    run = formations.start(scenario, mode="realtime", out=out, speed=4.0)
    assert isinstance(run, LiveRun)
    run.begin()
    try:
        run.wait_until(1.0)
        truth = run.truth()
        assert truth is not None
        spot = (truth.robots[2].x - 0.7, truth.robots[2].y + 0.8)
        robot = run.add_robot(*spot)
        switched_at = run.switch("column", robots=[0, 1, 2, robot])
        moved: Truth | None = None
        for _ in range(1200):  # up to 60 s of wall time for its agent to start
            truth = run.truth()
            if truth is not None and len(truth.robots) == 4 and truth.robots[3].v > 0:
                moved = truth
                break
            time.sleep(0.05)
        assert moved is not None, "robot 3's agent never moved it"
        gap = _gap(moved, 3, 2, 0.5 + 0.2)
        deadline_s = moved.t_s + 10.0 + gap / CLOSING_M_S
        run.wait_until(deadline_s)
    finally:
        run.stop()
    assert robot == 3 and gap > 0.5  # it had to catch up
    truths = read_recording(out).truths
    joined = next(k for k, t in enumerate(truths) if len(t.robots) == 4)
    assert truths[joined].tick * 0.05 <= switched_at  # the body is in before the switch's tick
    assert (truths[joined].robots[3].x, truths[joined].robots[3].y) == spot and truths[joined].robots[3].v == 0.0
    window = [t for t in truths[joined:] if t.t <= deadline_s]
    poses = np.array([[(r.x, r.y, r.phi) for r in sorted(t.robots, key=lambda r: r.id)] for t in window])
    column = formation_relations("column", [0, 1, 2, 3], 0.1)
    errors, _ = follower_errors(poses, reference_headings(poses[:, :, 2], 0.05), column, np.full(4, 0.1))
    team = np.nanmax(errors, axis=1)
    above = np.flatnonzero(team >= REALTIME_CONVERGED_M)
    assert len(above) and above[-1] + 1 < len(team) - 20, (
        f"the column of four is not below {REALTIME_CONVERGED_M} m for the last second before "
        f"t = {deadline_s:.1f} s (gap {gap:.2f} m at its first move, t = {moved.t_s:.2f} s): "
        f"E = {team[-1]:.3f} m at the end"
    )
    assert {"sense", "cmd", "state", "diag"} <= _channels(out)[3]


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
