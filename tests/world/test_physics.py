"""Unicycle kinematics and collision resolution."""

from __future__ import annotations

import numpy as np
import pytest

from protocol.geometry import wrap_angles as wrap
from world.arena import Arena, make_arena
from world.physics import Contact, resolve_collisions, step_unicycle

R = 0.1
V, DT, STEPS = 0.3, 0.05, 200


def test_wrap() -> None:
    a = wrap(np.array([0.0, np.pi, -np.pi, 3 * np.pi, -3 * np.pi, 2 * np.pi, 7.0, -1e-20]))
    assert a == pytest.approx([0.0, np.pi, np.pi, np.pi, np.pi, 0.0, 7.0 - 2 * np.pi, -1e-20])
    big = wrap(np.linspace(-100, 100, 10001))
    assert np.all((big > -np.pi) & (big <= np.pi))


def test_step_unicycle_analytic() -> None:
    p = np.array([[0.0, 0.0, 0.0], [1.0, 2.0, np.pi / 2], [0.0, 0.0, 3.0]])
    out = step_unicycle(p, np.array([1.0, 2.0, 0.0]), np.array([0.0, 0.0, 1.0]), 0.5)
    assert out[0] == pytest.approx([0.5, 0.0, 0.0])
    assert out[1] == pytest.approx([1.0, 3.0, np.pi / 2])
    assert out[2] == pytest.approx([0.0, 0.0, 3.5 - 2 * np.pi])  # pure rotation, wrapped
    assert np.array_equal(p[0], [0.0, 0.0, 0.0])  # input untouched


def _drive(poses: np.ndarray, arena: Arena, steps: int = STEPS) -> tuple[list[np.ndarray], list[list[Contact]]]:
    n = poses.shape[0]
    radii = np.full(n, R)
    traj, contacts = [], []
    for _ in range(steps):
        poses = step_unicycle(poses, np.full(n, V), np.zeros(n), DT)
        poses, c = resolve_collisions(poses, radii, arena)
        traj.append(poses)
        contacts.append(c)
    return traj, contacts


def test_drive_into_wall_stops_at_contact() -> None:
    arena = make_arena((-3.0, -3.0, 2.0, 3.0))
    traj, contacts = _drive(np.array([[0.0, 0.3, 0.0]]), arena)
    xs = np.array([p[0, 0] for p in traj])
    assert np.all(xs <= 2.0 - R)
    assert xs[-1] == pytest.approx(2.0 - R, abs=1e-9)
    assert all(p[0, 1] == 0.3 and p[0, 2] == 0.0 for p in traj)
    last = contacts[-1]
    assert len(last) == 1 and last[0].b == -1 and last[0].kind == "wall"
    assert (last[0].x, last[0].y) == pytest.approx((2.0, 0.3))
    assert contacts[0] == []


def test_drive_into_circle() -> None:
    arena = make_arena((-5.0, -5.0, 5.0, 5.0), [(2.0, 0.0, 0.3)])
    traj, contacts = _drive(np.array([[0.0, 0.0, 0.0]]), arena)
    d = np.array([np.hypot(p[0, 0] - 2.0, p[0, 1]) for p in traj])
    assert np.all(d >= R + 0.3)
    assert d[-1] == pytest.approx(R + 0.3, abs=1e-9)
    c = contacts[-1]
    assert len(c) == 1 and c[0].b == -2 and c[0].kind == "circle" and c[0].index == 0
    assert (c[0].x, c[0].y) == pytest.approx((1.7, 0.0))


def test_drive_into_polygon() -> None:
    square = [(1.0, -1.0), (2.0, -1.0), (2.0, 1.0), (1.0, 1.0)]
    arena = make_arena((-5.0, -5.0, 5.0, 5.0), [], [square, [(3.0, 3.0), (4.0, 3.0), (4.0, 4.0)]])
    traj, contacts = _drive(np.array([[0.0, 0.2, 0.0]]), arena)
    xs = np.array([p[0, 0] for p in traj])
    assert np.all(xs <= 1.0 - R)
    assert xs[-1] == pytest.approx(1.0 - R, abs=1e-9)
    c = contacts[-1]
    assert len(c) == 1 and c[0].b == -1000 and c[0].kind == "polygon" and c[0].index == 0
    assert (c[0].x, c[0].y) == pytest.approx((1.0, 0.2))


def test_head_on_robots_never_overlap() -> None:
    arena = make_arena((-5.0, -5.0, 5.0, 5.0))
    traj, contacts = _drive(np.array([[-1.0, 0.0, 0.0], [1.0, 0.0, np.pi]]), arena)
    gaps = np.array([np.hypot(*(p[1, :2] - p[0, :2])) for p in traj])
    assert np.all(gaps >= 2 * R - 1e-9)
    assert gaps[-1] == pytest.approx(2 * R, abs=1e-9)
    assert traj[-1][0, 0] == pytest.approx(-R, abs=1e-9)
    touching = [c for c in contacts if c]
    assert touching, "head-on collision must report contacts"
    for c in touching:
        assert len(c) == 1 and (c[0].a, c[0].b, c[0].kind) == (0, 1, "robot")
        assert c[0].x == pytest.approx(0.0, abs=1e-9)


def test_no_contacts_when_apart() -> None:
    arena = make_arena((-5.0, -5.0, 5.0, 5.0), [(2.0, 2.0, 0.3)], [[(-2.0, -2.0), (-1.0, -2.0), (-1.0, -1.0)]])
    poses = np.array([[0.0, 0.0, 0.1], [0.3, 0.0, 0.2], [1.5, 1.5, 0.0]])
    out, contacts = resolve_collisions(poses, np.full(3, R), arena)
    assert contacts == []
    assert np.array_equal(out, poses)


def test_centre_inside_polygon_pushed_out_nearest_edge() -> None:
    square = [(0.0, 0.0), (2.0, 0.0), (2.0, 1.0), (0.0, 1.0)]
    arena = make_arena((-5.0, -5.0, 5.0, 5.0), [], [square])
    poses = np.array([[0.7, 0.8, 1.0], [1.9, 0.4, -2.0]])
    out, contacts = resolve_collisions(poses, np.full(2, R), arena)
    assert out[0] == pytest.approx([0.7, 1.0 + R, 1.0], abs=1e-9)  # through the top edge
    assert out[1] == pytest.approx([2.0 + R, 0.4, -2.0], abs=1e-9)  # through the right edge
    assert [(c.a, c.b) for c in contacts] == [(0, -1000), (1, -1000)]


def test_centre_outside_walls_clamped_and_inactive_untouched() -> None:
    arena = make_arena((0.0, 0.0, 1.0, 1.0))
    poses = np.array([[-0.3, 0.5, 0.0], [0.95, 0.95, 0.0], [-5.0, -5.0, 0.0]])
    out, contacts = resolve_collisions(poses, np.full(3, R), arena, active=np.array([True, True, False]))
    assert out[0, :2] == pytest.approx([R, 0.5])
    assert out[1, :2] == pytest.approx([1.0 - R, 1.0 - R])
    assert np.array_equal(out[2], poses[2])
    got = np.array(sorted((c.a, c.x, c.y) for c in contacts))
    assert got == pytest.approx(np.array([[0, 0.0, 0.5], [1, 0.9, 1.0], [1, 1.0, 0.9]]))
    assert all(c.b == -1 for c in contacts)


def _crowd(seed: int, n: int) -> tuple[np.ndarray, np.ndarray, Arena]:
    rng = np.random.default_rng(seed)
    side = 2.0 * np.sqrt(n)
    circles = [(float(x), float(y), 0.3) for x, y in rng.uniform(1, side - 1, (n // 5, 2))]
    polygons = [[(2.0, 2.0), (3.0, 2.0), (3.0, 2.6), (2.5, 3.2), (2.0, 2.6)]]
    arena = make_arena((0.0, 0.0, side, side), circles, polygons)
    poses = np.column_stack([rng.uniform(0, side, n), rng.uniform(0, side, n), rng.uniform(-3, 3, n)])
    # a packed cluster (spacing 0.21 m, jitter +-0.02 m, so bodies overlap) from
    # the corner over the polygon, like robots pushing after a 0.015 m step
    g = np.arange(0.1, 3.6, 0.21)
    lattice = np.array([(x, y) for x in g for y in g])
    ring = np.hypot(lattice[:, 0] - 2.5, lattice[:, 1] - 2.6)
    corner = (lattice[:, 0] < 0.5) & (lattice[:, 1] < 0.5)
    lattice = np.vstack([lattice[corner], lattice[(ring > 0.55) & (ring < 1.0)]])[: n // 2]
    k = lattice.shape[0]
    poses[:k, :2] = lattice + rng.uniform(-0.02, 0.02, (k, 2))
    return poses, np.full(n, R), arena


def _check_resolved(out: np.ndarray, radii: np.ndarray, arena: Arena) -> None:
    xy = out[:, :2]
    xmin, ymin, xmax, ymax = arena.bounds
    assert np.all(xy[:, 0] - radii >= xmin) and np.all(xy[:, 0] + radii <= xmax)
    assert np.all(xy[:, 1] - radii >= ymin) and np.all(xy[:, 1] + radii <= ymax)
    c = arena.circles
    d = np.hypot(xy[:, None, 0] - c[None, :, 0], xy[:, None, 1] - c[None, :, 1])
    assert np.all(d >= radii[:, None] + c[None, :, 2])
    dd = np.hypot(xy[:, None, 0] - xy[None, :, 0], xy[:, None, 1] - xy[None, :, 1])
    dd[np.diag_indices(len(xy))] = np.inf
    assert np.all(dd >= radii[:, None] + radii[None, :] - 1e-9)


@pytest.mark.parametrize(("seed", "n"), [(0, 40), (1, 300)])
def test_dense_and_culled_agree_and_resolve(seed: int, n: int) -> None:
    poses, radii, arena = _crowd(seed, n)
    dense, c_dense = resolve_collisions(poses, radii, arena, method="dense")
    culled, c_culled = resolve_collisions(poses, radii, arena, method="culled")
    assert np.array_equal(dense, culled)
    assert c_dense == c_culled
    assert np.array_equal(dense[:, 2], poses[:, 2])
    _check_resolved(dense, radii, arena)
    keys = [(c.a, c.b, c.x, c.y) for c in c_dense]
    assert len(set(keys)) == len(keys)
    pairs = [(c.a, c.b) for c in c_dense if c.b != -1]
    assert len(set(pairs)) == len(pairs)  # each pair once (walls: once per side)
    assert any(c.kind == "robot" for c in c_dense) and any(c.kind == "polygon" for c in c_dense)


def test_jam_keeps_statics_exact_and_reduces_overlap() -> None:
    rng = np.random.default_rng(7)
    arena = make_arena((0.0, 0.0, 5.0, 5.0), [(0.8, 0.8, 0.2)])
    poses = np.column_stack([rng.uniform(0, 0.6, (30, 2)), np.zeros(30)])  # 30 bodies, 0.36 m^2
    radii = np.full(30, R)
    out, _ = resolve_collisions(poses, radii, arena, iterations=8)
    xy = out[:, :2]
    assert np.all(xy >= R) and np.all(np.hypot(xy[:, 0] - 0.8, xy[:, 1] - 0.8) >= 0.3)

    def worst(p: np.ndarray) -> float:
        dd = np.hypot(p[:, None, 0] - p[None, :, 0], p[:, None, 1] - p[None, :, 1])
        dd[np.diag_indices(len(p))] = np.inf
        return float(2 * R - dd.min())

    assert worst(xy) < worst(poses[:, :2])
    full, _ = resolve_collisions(poses, radii, arena, iterations=3000)
    assert worst(full[:, :2]) <= 1e-9


def test_validation() -> None:
    arena = make_arena((0.0, 0.0, 1.0, 1.0))
    with pytest.raises(ValueError, match="poses"):
        resolve_collisions(np.zeros((2, 2)), np.full(2, R), arena)
    with pytest.raises(ValueError, match="radii"):
        resolve_collisions(np.zeros((2, 3)), np.full(2, -R), arena)
    with pytest.raises(ValueError, match="dt"):
        step_unicycle(np.zeros((1, 3)), np.zeros(1), np.zeros(1), -1.0)
