"""The measures of recording/metrics.py on trajectories whose answers are known in closed form."""

from __future__ import annotations

import math

import numpy as np
import pytest

from protocol.messages import Relation
from recording.metrics import (
    PhaseSpec,
    count_collisions,
    follower_errors,
    measure_phase,
    measure_phases,
    min_separation,
    phases_with_losses,
    reference_headings,
)

DT = 0.05
R = 0.1
D = 0.5 + 2 * R  # the centre distance of a column pair with d = 0.5
COLUMN = (Relation(robot=0), Relation(robot=1, leader=0, kind="column", d=0.5))


def test_the_reference_heading_is_a_3_s_low_pass() -> None:
    """A step of 1 rad: phibar(t) = 1 - exp(-t / 3 s) exactly (the discrete filter is exact)."""
    phi = np.ones((400, 1))
    phi[0] = 0.0
    phibar = reference_headings(phi, DT)
    for t in (0.5, 3.0, 9.0):
        assert phibar[round(t / DT), 0] == pytest.approx(1 - math.exp(-t / 3.0), abs=1e-12)
    # a 0.3 s constant would be nearly there after 3 s: the 3 s is what the measure uses
    assert reference_headings(phi, DT, tau_s=0.3)[60, 0] > 0.99


def test_the_reference_heading_turns_the_short_way_round() -> None:
    phi = np.array([[3.1], [-3.1]])  # across +-pi: a turn of 0.083 rad, not of 6.2
    phibar = reference_headings(np.repeat(phi, [1, 100], axis=0), DT)
    assert abs(phibar[-1, 0] - 3.1) < 0.09 and phibar[-1, 0] > 3.1


def _column(T: int) -> np.ndarray:
    """The leader at (10, 0) heading 0; its follower on its place D behind."""
    poses = np.zeros((T, 2, 3))
    poses[:, 0, 0] = 10.0
    poses[:, 1, 0] = 10.0 - D
    return poses


def test_a_known_decay_gives_the_known_settling_time_and_errors() -> None:
    """The follower's lateral error e(t) = 0.5 exp(-t / 2 s): within 0.1 D = 0.07 m from
    t = 2 ln(0.5 / 0.07) = 3.932 s, i.e. tick 79 (3.95 s)."""
    T = 400
    poses = _column(T)
    t = np.arange(T) * DT
    poses[:, 1, 1] = 0.5 * np.exp(-t / 2.0)
    result = measure_phase(
        PhaseSpec(0, "column", COLUMN, converge_within_s=4.0),
        T,
        poses,
        reference_headings(poses[:, :, 2], DT),
        np.full(2, R),
        DT,
    )
    assert result.settling_s == pytest.approx(79 * DT)
    assert result.converged and result.on_time and result.final_within_tolerance
    assert result.final_error_m == pytest.approx(0.5 * math.exp(-t[-1] / 2.0))
    assert result.max_error_after_settle_m == pytest.approx(0.5 * math.exp(-79 * DT / 2.0))
    last10 = 0.5 * np.exp(-t[-200:] / 2.0)
    assert result.steady_error_m == pytest.approx(float(last10.mean()))
    late = measure_phase(
        PhaseSpec(0, "column", COLUMN, converge_within_s=3.9),
        T,
        poses,
        reference_headings(poses[:, :, 2], DT),
        np.full(2, R),
        DT,
    )
    assert late.converged and not late.on_time


def test_the_hold_must_last_hold_s() -> None:
    """Within tolerance for 4.95 s, then out: no settling with hold_s = 5."""
    T = 300
    poses = _column(T)
    poses[100:, 1, 1] = 0.2
    assert (
        measure_phase(
            PhaseSpec(0, "column", COLUMN), T, poses, reference_headings(poses[:, :, 2], DT), np.full(2, R), DT
        ).settling_s
        is None
    )
    poses[101:, 1, 1] = 0.2
    poses[100, 1, 1] = 0.0  # 101 ticks within: 5.0 s held
    assert (
        measure_phase(
            PhaseSpec(0, "column", COLUMN), T, poses, reference_headings(poses[:, :, 2], DT), np.full(2, R), DT
        ).settling_s
        == 0.0
    )


def test_a_leader_turning_in_place_swings_the_place_with_the_3_s_reference() -> None:
    """The leader turns to +90 deg at t = 10 s; the follower stays. Its place turns with
    phibar, so 3 s later (60 filter steps from tick 200 on) the error is 2 D sin(phibar / 2),
    phibar = (pi/2)(1 - 1/e)."""
    T = 400
    poses = _column(T)
    poses[200:, 0, 2] = math.pi / 2
    phibar = reference_headings(poses[:, :, 2], DT)
    errors, scale = follower_errors(poses, phibar, COLUMN, np.full(2, R))
    turned = math.pi / 2 * (1 - math.exp(-3.0 / 3.0))
    assert errors[259, 1] == pytest.approx(2 * D * math.sin(turned / 2), rel=1e-9)
    assert scale[1] == pytest.approx(D) and np.isnan(errors[:, 0]).all()
    fast = reference_headings(poses[:, :, 2], DT, tau_s=0.3)
    assert follower_errors(poses, fast, COLUMN, np.full(2, R))[0][259, 1] > 1.4 * errors[259, 1]


def test_a_line_follower_is_measured_on_its_side() -> None:
    T = 10
    poses = np.zeros((T, 2, 3))
    poses[:, 1, 1] = -D  # on the leader's right
    right = (Relation(robot=0), Relation(robot=1, leader=0, kind="line", d=0.5, side=-1))
    left = (Relation(robot=0), Relation(robot=1, leader=0, kind="line", d=0.5, side=1))
    phibar = reference_headings(poses[:, :, 2], DT)
    assert follower_errors(poses, phibar, right, np.full(2, R))[0][-1, 1] == pytest.approx(0.0)
    assert follower_errors(poses, phibar, left, np.full(2, R))[0][-1, 1] == pytest.approx(2 * D)


def test_a_tick_without_truth_breaks_a_hold_and_is_not_an_error() -> None:
    T = 300
    poses = _column(T)
    poses[50] = np.nan  # within tolerance before and after, but no 5 s hold spans the gap
    result = measure_phases([PhaseSpec(0, "column", COLUMN)], poses, np.full(2, R), DT)[0]
    assert result.settling_s == pytest.approx(51 * DT)  # held only from after the gap
    assert result.final_error_m == pytest.approx(0.0)


def test_phases_after_the_end_and_losses_do_not_crash() -> None:
    T = 100
    alive = np.ones((T, 3), dtype=bool)
    alive[40:, 2] = False
    team = (
        Relation(robot=0),
        Relation(robot=1, leader=0, kind="column", d=0.5),
        Relation(robot=2, leader=1, kind="column", d=0.5),
    )
    phases = [PhaseSpec(0, "column", team), PhaseSpec(500, "column", team, command=1)]
    parts = phases_with_losses(phases, alive, DT)
    assert [p.start_tick for p in parts] == [0, 40]
    assert parts[1].lost == (2,) and parts[1].relations == team[:2]


def test_separation_and_contact_episodes() -> None:
    poses = np.zeros((3, 2, 3))
    poses[:, 1, 0] = [1.0, 0.25, 0.5]
    assert min_separation(poses, np.full(2, R)) == pytest.approx(0.05)
    assert count_collisions([[], [(0, "robot", 1)], [(0, "robot", 1)], [], [(0, "robot", 1)]]) == 2


def test_a_phase_not_judged_stays_not_judged_when_losses_split_it() -> None:
    T = 100
    alive = np.ones((T, 3), dtype=bool)
    alive[:10, 2] = False  # robot 2 appears late (a realtime start)
    team = (
        Relation(robot=0),
        Relation(robot=1, leader=0, kind="column", d=0.5),
        Relation(robot=2, leader=1, kind="column", d=0.5),
    )
    phases = [
        PhaseSpec(0, "column", team),
        PhaseSpec(50, "column", team, command=1, counts=False),
        PhaseSpec(80, "column", team, command=2),
    ]
    parts = phases_with_losses(phases, alive, DT)
    assert [(p.start_tick, p.counts) for p in parts] == [(0, False), (10, True), (50, False), (80, True)]
