"""A phase is measured as the team lived it: from a loss on, without the dead robot and with its
followers re-attached as the agents' own loss policy does (recording.metrics.phases_with_losses)."""

from __future__ import annotations

import numpy as np

from agents.formations import column
from deploy.summary import summarize
from protocol.messages import Relation
from recording.metrics import PhaseSpec, measure_phases, phases_with_losses

DT = 0.05
T = 400  # 20 s
D, R = 0.5, 0.1
GAP = D + 2 * R  # centre to centre
TEAM = (Relation(robot=0), column(1, 0, D), column(2, 1, D))
RADII = np.full(3, R)


def _column_run(kill_tick: int | None = None, rejoin_tick: int = 0) -> np.ndarray:
    """(T, 3, 3): a perfect column along +x at 0.2 m/s; robot 1 stops dead at ``kill_tick`` and
    robot 2 takes its place behind robot 0 at ``rejoin_tick``."""
    x0 = 0.2 * DT * np.arange(T)
    poses = np.zeros((T, 3, 3))
    for i in range(3):
        poses[:, i, 0] = x0 - i * GAP
    if kill_tick is not None:
        poses[kill_tick:, 1, 0] = poses[kill_tick, 1, 0]
        poses[kill_tick:, 2, 0] = poses[kill_tick, 2, 0]  # robot 2 waits ...
        poses[rejoin_tick:, 2, 0] = x0[rejoin_tick:] - GAP  # ... then is behind robot 0
    return poses


def _alive(dead: range, robot: int = 1) -> np.ndarray:
    alive = np.ones((T, 3), dtype=bool)
    alive[dead, robot] = False
    return alive


PHASE = PhaseSpec(start_tick=0, formation="column", relations=TEAM, converge_within_s=4.0, hold_s=2.0)


def test_a_killed_robot_is_left_out_and_its_follower_measured_behind_the_leader_s_leader() -> None:
    poses = _column_run(kill_tick=100, rejoin_tick=160)
    alive = _alive(range(100, T))
    parts = phases_with_losses([PHASE], alive, DT)
    assert [(p.start_tick, p.formation, p.lost, p.counts) for p in parts] == [
        (0, "column", (), True),  # 5 s long: past its 4 s deadline, so it is judged
        (100, "column, 1 lost", (1,), True),  # the phase's last part
    ]
    assert {r.robot: r.leader for r in parts[1].relations} == {0: None, 2: 0}
    first, lost = measure_phases([PHASE], poses, RADII, DT, alive)
    assert first.converged and first.on_time and first.final_error_m < 1e-9
    assert lost.converged and abs(lost.settling_s - 3.0) < 1e-9  # robot 2 in place 60 ticks on
    assert lost.final_error_m < 1e-9
    # without the truth's alive flags the dead robot's place is still measured: the old report
    blind = measure_phases([PHASE], poses, RADII, DT)
    assert len(blind) == 1 and blind[0].final_error_m > 3.0  # 3 m travelled since the loss
    summary = summarize(poses, [[] for _ in range(T)], [PHASE], list(RADII), DT, alive=alive)
    assert summary["converged"] is True


def test_a_passing_loss_is_reported_but_not_judged() -> None:
    poses = _column_run()  # robot 1 freezes in place for 1 s, then is back
    alive = _alive(range(100, 120))
    parts = phases_with_losses([PHASE], alive, DT)
    assert [(p.formation, p.counts) for p in parts] == [
        ("column", True),
        ("column, 1 lost", False),
        ("column, all back", True),
    ]
    results = measure_phases([PHASE], poses, RADII, DT, alive)
    assert not results[1].converged  # 1 s is shorter than hold_s: it cannot settle ...
    summary = summarize(poses, [[] for _ in range(T)], [PHASE], list(RADII), DT, alive=alive)
    assert summary["converged"] is True  # ... and does not fail the run


def test_a_lost_team_leader_is_replaced_by_its_lowest_numbered_follower() -> None:
    parts = phases_with_losses([PHASE], _alive(range(100, T), robot=0), DT)
    assert {r.robot: (r.leader, r.kind) for r in parts[1].relations} == {1: (None, None), 2: (1, "column")}


def test_with_the_stop_policy_a_follower_of_a_dead_robot_is_not_measured() -> None:
    parts = phases_with_losses([PHASE], _alive(range(100, T)), DT, reattach=False)
    assert {r.robot: r.leader for r in parts[1].relations} == {0: None, 2: None}
