"""The formation catalogue (paper section 5, design.md section 6) and its geometry.

A formation is data: for every robot, its leader and relation.  Robot 0 leads
the team (no leader).  Geometry of the desired position of follower i, with
h = (cos phi_j, sin phi_j), n = (-sin phi_j, cos phi_j) and D = d + R_i + R_j:
line p_j + s D n; column p_j - D h; oblique p_j + D sin(theta) n - D cos(theta) h.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence

from msgspec.structs import replace

from agents.dynamics import virtual_gap
from protocol.messages import Relation


def leader(robot: int) -> Relation:
    return Relation(robot=robot)


def line(robot: int, of: int, d: float, side: int = 1) -> Relation:
    if side not in (-1, 1):
        raise ValueError(f"a line relation's side must be +1 (leader's left) or -1 (right), got {side}")
    return Relation(robot=robot, leader=of, kind="line", d=d, side=1 if side > 0 else -1)


def column(robot: int, of: int, d: float) -> Relation:
    return Relation(robot=robot, leader=of, kind="column", d=d)


def oblique(robot: int, of: int, d: float, theta: float) -> Relation:
    return Relation(robot=robot, leader=of, kind="oblique", d=d, theta=theta)


def _need(name: str, n: int, at_least: int) -> None:
    if n < at_least:
        raise ValueError(f"formation {name!r} needs at least {at_least} robots, got {n}")


def _tail(relations: list[Relation], n: int, after: int, d: float) -> list[Relation]:
    """Extra robots beyond a shape's own: a column behind robot ``after``."""
    previous = after
    for robot in range(len(relations), n):
        relations.append(column(robot, previous, d))
        previous = robot
    return relations


def make_line(n: int, d: float, radius: float, side: int = 1) -> list[Relation]:
    """Each robot abreast of the previous one (Fig. 6): 1 line 0, 2 line 1, ..."""
    return [leader(0)] + [line(i, i - 1, d, side) for i in range(1, n)]


def make_column(n: int, d: float, radius: float, order: Sequence[int] | None = None) -> list[Relation]:
    """Each robot behind the previous one in ``order`` (default 0, 1, 2, ...; Figs. 8-10)."""
    order = list(order) if order is not None else list(range(n))
    if sorted(order) != list(range(n)) or order[0] != 0:
        raise ValueError(f"column order {order} must start with 0 and name each of the {n} robots once")
    relations = [leader(0)] + [column(order[k], order[k - 1], d) for k in range(1, n)]
    return sorted(relations, key=lambda r: r.robot)


def make_square(n: int, d: float, radius: float, side: int = -1) -> list[Relation]:
    """Two abreast (Fig. 8): 1 line 0, then each robot i >= 2 in column behind i - 2."""
    _need("square", n, 4)
    return [leader(0), line(1, 0, d, side)] + [column(i, i - 2, d) for i in range(2, n)]


def make_diamond(n: int, d: float, radius: float, theta: float = math.pi / 4) -> list[Relation]:
    """1 oblique(0, +theta), 2 oblique(0, -theta), 3 column 0 (Fig. 9).

    Robot 3's gap d_3 = 2 D cos(theta) - 2R closes the rhombus (with d_3 = d
    the shape is a kite, design.md 5.1).
    """
    _need("diamond", n, 4)
    centre = d + 2 * radius
    d3 = 2 * centre * math.cos(theta) - 2 * radius
    rel = [leader(0), oblique(1, 0, d, theta), oblique(2, 0, d, -theta), column(3, 0, d3)]
    return _tail(rel, n, 3, d)


def star_gaps(d: float, radius: float) -> tuple[float, float]:
    """Gaps that make star-a and star-b one geometric star (Fig. 11).

    star-a puts 1 and 2 at D_a (30 deg) from 0; star-b puts 3 behind 0 and 1, 2
    at 60 deg from 3.  They coincide when D_3 = D_b = D_a / sqrt(3).
    Returns (gap of the obliques to 0 in star-a, gap of 3 and of the obliques to 3).
    """
    centre_a = d + 2 * radius
    return d, centre_a / math.sqrt(3) - 2 * radius


def make_star_a(n: int, d: float, radius: float) -> list[Relation]:
    """Fig. 11 left: 1 oblique(0, +pi/6), 2 oblique(0, -pi/6), 3 column 0."""
    _need("star-a", n, 4)
    d_a, d_b = star_gaps(d, radius)
    rel = [leader(0), oblique(1, 0, d_a, math.pi / 6), oblique(2, 0, d_a, -math.pi / 6), column(3, 0, d_b)]
    return _tail(rel, n, 3, d)


def make_star_b(n: int, d: float, radius: float) -> list[Relation]:
    """Fig. 11 right: 3 column 0, 1 oblique(3, +pi/3), 2 oblique(3, -pi/3)."""
    _need("star-b", n, 4)
    _, d_b = star_gaps(d, radius)
    rel = [leader(0), oblique(1, 3, d_b, math.pi / 3), oblique(2, 3, d_b, -math.pi / 3), column(3, 0, d_b)]
    return _tail(rel, n, 3, d)


def make_hexagon(n: int, d: float, radius: float) -> list[Relation]:
    """Fig. 12: 1 obl(0, +pi/3), 2 obl(0, -pi/3), 3 col 1, 4 col 2, 5 col 0 at 2D - 2R."""
    _need("hexagon", n, 6)
    centre = d + 2 * radius
    rel = [
        leader(0),
        oblique(1, 0, d, math.pi / 3),
        oblique(2, 0, d, -math.pi / 3),
        column(3, 1, d),
        column(4, 2, d),
        column(5, 0, 2 * centre - 2 * radius),
    ]
    return _tail(rel, n, 5, d)


CATALOGUE: dict[str, Callable[..., list[Relation]]] = {
    "line": make_line,
    "column": make_column,
    "square": make_square,
    "diamond": make_diamond,
    "star-a": make_star_a,
    "star-b": make_star_b,
    "hexagon": make_hexagon,
}


def validate_team(relations: Sequence[Relation], radii: dict[int, float]) -> None:
    """Check that relations form one tree rooted at a single leader; ValueError if not."""
    by_robot = {r.robot: r for r in relations}
    if sorted(by_robot) != sorted(radii) or len(by_robot) != len(relations):
        raise ValueError(
            f"relations name robots {sorted(r.robot for r in relations)}, "
            f"the team is {sorted(radii)}: give each robot exactly one relation"
        )
    roots = [r.robot for r in relations if r.leader is None]
    if len(roots) != 1:
        raise ValueError(f"exactly one robot must lead the team (no leader), found {roots}")
    for r in relations:
        if r.leader is None:
            continue
        if r.kind is None:
            raise ValueError(f"robot {r.robot} has leader {r.leader} but no relation kind")
        if r.leader not in by_robot:
            raise ValueError(f"robot {r.robot} follows {r.leader}, who is not in the team")
        if r.kind == "oblique":
            virtual_gap(r.d, r.theta, radii[r.robot], radii[r.leader])
        seen = {r.robot}
        up: int | None = r.leader
        while up is not None:
            if up in seen:
                raise ValueError(f"robot {r.robot}'s chain of leaders loops through {up}")
            seen.add(up)
            up = by_robot[up].leader


def desired_position(
    relation: Relation, x_j: float, y_j: float, phi_j: float, radius_i: float, radius_j: float
) -> tuple[float, float]:
    """p_i*: where the follower should be, given its leader's pose (design.md section 6)."""
    centre = relation.d + radius_i + radius_j
    hx, hy = math.cos(phi_j), math.sin(phi_j)
    nx, ny = -hy, hx
    if relation.kind == "line":
        return x_j + relation.side * centre * nx, y_j + relation.side * centre * ny
    if relation.kind == "column":
        return x_j - centre * hx, y_j - centre * hy
    if relation.kind == "oblique":
        s, c = math.sin(relation.theta), math.cos(relation.theta)
        return x_j + centre * (s * nx - c * hx), y_j + centre * (s * ny - c * hy)
    raise ValueError(f"robot {relation.robot} has no leader: it has no desired position")


def relation_after_losses(
    relation: Relation,
    team: Mapping[int, Relation],
    gone: set[int],
    reattach: bool = True,
) -> Relation:
    """What the leader-loss policy makes of ``relation`` when the robots in ``gone`` are lost.

    Re-attach (the default): follow the nearest surviving leader up the chain, with the same
    relation; if the whole chain up to the team leader is gone, the lowest-numbered surviving
    follower of the last lost one leads the team and the others follow it (every agent, and
    the measures, compute the same choice). Otherwise: stop safely (kind None).
    """
    if relation.leader is None or relation.leader not in gone:
        return relation
    if not reattach:
        return replace(relation, kind=None)
    leader: int | None = relation.leader
    seen = {relation.robot}
    last = relation.leader
    while leader is not None and leader in gone and leader not in seen:
        seen.add(leader)
        last = leader
        leader = team[leader].leader
    if leader is not None and leader not in seen:
        return replace(relation, leader=leader)
    heirs = sorted(r.robot for r in team.values() if r.leader == last and r.robot not in gone)
    if not heirs or heirs[0] == relation.robot:
        return Relation(robot=relation.robot)
    return replace(relation, leader=heirs[0])
