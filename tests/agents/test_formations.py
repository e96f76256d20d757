"""The formation catalogue and its geometry (agents/formations.py, design.md section 6).

Expected positions are computed by hand: leader at p_j, heading phi_j,
h = (cos phi_j, sin phi_j), n = (-sin phi_j, cos phi_j), D = d + 2R = 0.7 m.
"""

from __future__ import annotations

import math

import pytest

from agents.formations import (
    CATALOGUE,
    column,
    desired_position,
    leader,
    line,
    make_column,
    make_diamond,
    make_hexagon,
    make_star_a,
    make_star_b,
    oblique,
    star_gaps,
    validate_team,
)
from deploy.scenario import place
from protocol.messages import Relation

R = 0.1
d = 0.5
D = d + 2 * R  # 0.7
SQRT3 = math.sqrt(3.0)
SQRT2 = math.sqrt(2.0)
# leader at (1, 2) heading 30 deg: h = (sqrt3/2, 1/2), n = (-1/2, sqrt3/2)
XJ, YJ, PHIJ = 1.0, 2.0, math.radians(30)


def _radii(n: int) -> dict[int, float]:
    return dict.fromkeys(range(n), R)


def _dist(a: tuple[float, float], b: tuple[float, float]) -> float:
    return math.hypot(a[0] - b[0], a[1] - b[1])


# --- desired_position -------------------------------------------------------------


def test_desired_position_line_left() -> None:
    # p_j + D n = (1 - 0.35, 2 + 0.7 sqrt3/2) = (0.65, 2.606217782649107)
    x, y = desired_position(line(1, 0, d, 1), XJ, YJ, PHIJ, R, R)
    assert (x, y) == pytest.approx((0.65, 2.0 + 0.35 * SQRT3), abs=1e-12)


def test_desired_position_line_right() -> None:
    # p_j - D n = (1 + 0.35, 2 - 0.7 sqrt3/2) = (1.35, 1.393782217350893)
    x, y = desired_position(line(1, 0, d, -1), XJ, YJ, PHIJ, R, R)
    assert (x, y) == pytest.approx((1.35, 2.0 - 0.35 * SQRT3), abs=1e-12)


def test_desired_position_column() -> None:
    # p_j - D h = (1 - 0.7 sqrt3/2, 2 - 0.35) = (0.393782217350893, 1.65)
    x, y = desired_position(column(1, 0, d), XJ, YJ, PHIJ, R, R)
    assert (x, y) == pytest.approx((1.0 - 0.35 * SQRT3, 1.65), abs=1e-12)


def test_desired_position_oblique() -> None:
    # theta = pi/4: p_j + D/sqrt2 (n - h) = p_j + 0.7/sqrt2 (-1/2 - sqrt3/2, sqrt3/2 - 1/2)
    k = 0.7 / SQRT2
    x, y = desired_position(oblique(1, 0, d, math.pi / 4), XJ, YJ, PHIJ, R, R)
    assert (x, y) == pytest.approx((1.0 + k * (-0.5 - SQRT3 / 2), 2.0 + k * (SQRT3 / 2 - 0.5)), abs=1e-12)
    # theta = -pi/6 with the leader heading 0: p_j + D(-1/2 n - sqrt3/2 h) = (1 - 0.35 sqrt3, 2 - 0.35)
    x, y = desired_position(oblique(1, 0, d, -math.pi / 6), XJ, YJ, 0.0, R, R)
    assert (x, y) == pytest.approx((1.0 - 0.35 * SQRT3, 1.65), abs=1e-12)


def test_desired_position_unequal_radii_and_centre_distance() -> None:
    # D = 0.5 + 0.1 + 0.2 = 0.8; column behind a leader heading pi/2: (1, 2 - 0.8)
    x, y = desired_position(column(1, 0, d), XJ, YJ, math.pi / 2, 0.1, 0.2)
    assert (x, y) == pytest.approx((1.0, 1.2), abs=1e-12)
    for rel in (line(1, 0, d, 1), line(1, 0, d, -1), column(1, 0, d), oblique(1, 0, d, 0.9)):
        assert _dist(desired_position(rel, XJ, YJ, PHIJ, 0.1, 0.2), (XJ, YJ)) == pytest.approx(0.8, abs=1e-12)


def test_desired_position_of_team_leader_raises() -> None:
    with pytest.raises(ValueError, match="no leader"):
        desired_position(leader(0), XJ, YJ, PHIJ, R, R)


# --- validate_team ----------------------------------------------------------------


def test_validate_team_accepts_catalogue() -> None:
    for name, make in CATALOGUE.items():
        n = 6 if name == "hexagon" else 4
        validate_team(make(n, d, R), _radii(n))
    validate_team(make_column(4, d, R, order=[0, 3, 1, 2]), _radii(4))


def test_validate_team_rejects_loop() -> None:
    rels = [leader(0), column(1, 2, d), column(2, 3, d), column(3, 2, d)]
    with pytest.raises(ValueError, match="loops"):
        validate_team(rels, _radii(4))


def test_validate_team_rejects_two_leaders() -> None:
    rels = [leader(0), leader(1), column(2, 0, d)]
    with pytest.raises(ValueError, match="exactly one robot must lead"):
        validate_team(rels, _radii(3))


def test_validate_team_rejects_no_leader() -> None:
    rels = [column(0, 1, d), column(1, 0, d)]
    with pytest.raises(ValueError, match="exactly one robot must lead"):
        validate_team(rels, _radii(2))


def test_validate_team_rejects_unknown_leader() -> None:
    rels = [leader(0), column(1, 7, d)]
    with pytest.raises(ValueError, match="not in the team"):
        validate_team(rels, _radii(2))


def test_validate_team_rejects_negative_virtual_gap() -> None:
    # 0.7 cos(80 deg) - 0.2 = -0.078 m
    rels = [leader(0), oblique(1, 0, d, math.radians(80))]
    with pytest.raises(ValueError, match="negative virtual gap"):
        validate_team(rels, _radii(2))


def test_validate_team_rejects_missing_or_duplicate_relation() -> None:
    with pytest.raises(ValueError, match="exactly one relation"):
        validate_team([leader(0), column(1, 0, d)], _radii(3))
    with pytest.raises(ValueError, match="exactly one relation"):
        validate_team([leader(0), column(1, 0, d), column(1, 0, d)], _radii(2))


def test_validate_team_rejects_leader_without_kind() -> None:
    with pytest.raises(ValueError, match="no relation kind"):
        validate_team([leader(0), Relation(robot=1, leader=0)], _radii(2))


def test_make_column_rejects_bad_order() -> None:
    with pytest.raises(ValueError, match="column order"):
        make_column(4, d, R, order=[1, 0, 2, 3])
    with pytest.raises(ValueError, match="column order"):
        make_column(4, d, R, order=[0, 1, 1, 2])


# --- shapes ---------------------------------------------------------------------


def test_diamond_gap_closes_rhombus() -> None:
    rels = {r.robot: r for r in make_diamond(4, d, R)}
    # d_3 = 2 D cos(pi/4) - 2R = 0.7 sqrt2 - 0.2 = 0.789949493661167
    assert rels[3].kind == "column" and rels[3].leader == 0
    assert rels[3].d == pytest.approx(0.7 * SQRT2 - 0.2, abs=1e-12)
    assert rels[3].d == pytest.approx(0.789949493661167, abs=1e-12)
    theta = math.pi / 3
    rels60 = {r.robot: r for r in make_diamond(4, d, R, theta=theta)}
    assert rels60[3].d == pytest.approx(2 * 0.7 * 0.5 - 0.2, abs=1e-12)  # 2 D cos 60 - 2R = 0.5
    # placed: a rhombus of side D (0-1, 1-3, 3-2, 2-0)
    p = place(make_diamond(4, d, R), (0.0, 0.0, 0.0), R)
    for a, b in ((0, 1), (1, 3), (3, 2), (2, 0)):
        assert _dist(p[a], p[b]) == pytest.approx(D, abs=1e-9)
    assert p[3] == pytest.approx((-0.7 * SQRT2, 0.0), abs=1e-9)


def test_star_gaps_hand_values() -> None:
    d_a, d_b = star_gaps(d, R)
    assert d_a == d
    # D_b = D_a / sqrt3 = 0.7 / 1.7320508 = 0.404145188; gap 0.204145188
    assert d_b == pytest.approx(0.7 / SQRT3 - 0.2, abs=1e-12)


def test_star_a_and_star_b_are_the_same_star() -> None:
    pa = place(make_star_a(4, d, R), (0.0, 0.0, 0.0), R)
    pb = place(make_star_b(4, d, R), (0.0, 0.0, 0.0), R)
    for robot, (a, b) in enumerate(zip(pa, pb, strict=True)):
        assert a == pytest.approx(b, abs=1e-9), f"robot {robot}"
    # by hand (leader at the origin heading 0): 1, 2 at D_a (-cos 30, +-sin 30); 3 at (-D_a/sqrt3, 0)
    expected = [(0.0, 0.0), (-0.35 * SQRT3, 0.35), (-0.35 * SQRT3, -0.35), (-0.7 / SQRT3, 0.0)]
    for robot, (got, want) in enumerate(zip(pa, expected, strict=True)):
        assert got == pytest.approx(want, abs=1e-9), f"robot {robot}"


@pytest.mark.parametrize("pose", [(0.0, 0.0, 0.0), (2.0, -1.0, 1.1), (-3.0, 4.0, -2.5)])
def test_star_a_and_star_b_agree_in_any_pose(pose: tuple[float, float, float]) -> None:
    pa = place(make_star_a(4, d, R), pose, R)
    pb = place(make_star_b(4, d, R), pose, R)
    for a, b in zip(pa, pb, strict=True):
        assert a == pytest.approx(b, abs=1e-9)


def test_hexagon_is_regular() -> None:
    rels = {r.robot: r for r in make_hexagon(6, d, R)}
    assert rels[5].d == pytest.approx(2 * 0.7 - 0.2, abs=1e-12)  # 2D - 2R = 1.2
    p = place(list(rels.values()), (0.0, 0.0, 0.0), R)
    # by hand, with D = 0.7: 1 = D(-1/2, sqrt3/2), 2 = D(-1/2, -sqrt3/2), 3 = D(-3/2, sqrt3/2),
    # 4 = D(-3/2, -sqrt3/2), 5 = (-2D, 0)
    expected = [
        (0.0, 0.0),
        (-0.35, 0.35 * SQRT3),
        (-0.35, -0.35 * SQRT3),
        (-1.05, 0.35 * SQRT3),
        (-1.05, -0.35 * SQRT3),
        (-1.4, 0.0),
    ]
    for got, want in zip(p, expected, strict=True):
        assert got == pytest.approx(want, abs=1e-9)
    ring = [0, 1, 3, 5, 4, 2]  # around the perimeter
    for k in range(6):
        assert _dist(p[ring[k]], p[ring[(k + 1) % 6]]) == pytest.approx(D, abs=1e-9)
    centre = (-D, 0.0)
    for robot in range(6):
        assert _dist(p[robot], centre) == pytest.approx(D, abs=1e-9)  # circumradius = side


def test_tail_extends_with_a_column() -> None:
    rels = make_diamond(6, d, R)
    by = {r.robot: r for r in rels}
    assert (by[4].kind, by[4].leader, by[4].d) == ("column", 3, d)
    assert (by[5].kind, by[5].leader, by[5].d) == ("column", 4, d)
    validate_team(rels, _radii(6))


def test_shapes_need_enough_robots() -> None:
    with pytest.raises(ValueError, match="at least 6"):
        make_hexagon(5, d, R)
    with pytest.raises(ValueError, match="at least 4"):
        make_star_b(3, d, R)
