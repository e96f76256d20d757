"""Small-team fast paths ("auto") agree bit for bit with the general dense / culled paths."""

from __future__ import annotations

import numpy as np
import pytest

from world.arena import Arena, make_arena
from world.physics import _clear, resolve_collisions
from world.sensors import SensorLayout, read_ir

MAX = 0.8


def _layout(noise: float = 0.0) -> SensorLayout:
    return SensorLayout(np.linspace(-np.pi / 2, np.pi / 2, 11), np.pi / 10, 5, MAX, noise)


def _scene(rng: np.random.Generator, n: int, side: float = 4.0) -> tuple[np.ndarray, np.ndarray, Arena]:
    """Random small arena (0-20 circles, 0-3 polygons) and robots clustered so they see each other."""
    n_circ = int(rng.integers(0, 21))
    xy, r = rng.uniform(0, side, (n_circ, 2)), rng.uniform(0.05, 0.4, n_circ)
    circles = [(float(a), float(b), float(c)) for (a, b), c in zip(xy, r, strict=True)]
    polygons = []
    for _ in range(int(rng.integers(0, 4))):
        cx, cy = rng.uniform(0.8, side - 0.8, 2)
        k = int(rng.integers(3, 7))
        ang = np.sort(rng.uniform(0, 2 * np.pi, k))
        rad = rng.uniform(0.2, 0.6, k)
        polygons.append([(cx + r * np.cos(t), cy + r * np.sin(t)) for r, t in zip(rad, ang, strict=True)])
    arena = make_arena((0.0, 0.0, side, side), circles, polygons)
    centre = rng.uniform(0.5, side - 0.5, 2)
    xy = np.clip(centre + rng.normal(0.0, 0.5, (n, 2)), 0.12, side - 0.12)
    poses = np.column_stack([xy, rng.uniform(-np.pi, np.pi, n)])
    return poses, rng.uniform(0.08, 0.12, n), arena


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and a.tobytes() == b.tobytes()


@pytest.mark.parametrize("seed", range(40))
def test_read_ir_fast_path_matches_general(seed: int) -> None:
    rng = np.random.default_rng(seed)
    poses, radii, arena = _scene(rng, int(rng.integers(1, 9)))
    active = rng.random(poses.shape[0]) > 0.15
    layout = _layout()
    fast = read_ir(poses, radii, layout, arena, active=active)
    dense = read_ir(poses, radii, layout, arena, active=active, method="dense")
    culled = read_ir(poses, radii, layout, arena, active=active, method="culled")
    assert _same(fast, dense) and _same(fast, culled)
    noisy = _layout(0.02)
    a = read_ir(poses, radii, noisy, arena, np.random.default_rng(seed), active)
    b = read_ir(poses, radii, noisy, arena, np.random.default_rng(seed), active, method="dense")
    assert _same(a, b)


def test_read_ir_fast_path_sees_everything_in_range() -> None:
    """Robots inside obstacles' sensor range, inside a circle, at walls, beside each other."""
    square = [(1.0, 1.0), (1.6, 1.0), (1.6, 1.6), (1.0, 1.6)]
    arena = make_arena((0.0, 0.0, 3.0, 3.0), [(2.2, 2.2, 0.3), (0.5, 2.5, 0.2)], [square])
    poses = np.array(
        [
            [0.8, 1.3, 0.0],  # facing the square
            [2.2, 1.75, np.pi / 2],  # facing the circle
            [0.11, 0.5, np.pi],  # at the left wall
            [0.5, 2.5, 0.3],  # centre inside a circle
            [2.6, 0.4, 2.0],
            [2.6, 0.7, -2.0],  # two robots facing each other
        ]
    )
    radii = np.full(6, 0.1)
    fast = read_ir(poses, radii, _layout(), arena)
    assert _same(fast, read_ir(poses, radii, _layout(), arena, method="dense"))
    assert np.all(fast.min(axis=1) < MAX)  # every robot senses something


@pytest.mark.parametrize("seed", range(60))
def test_resolve_collisions_fast_path_matches_general(seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    n = int(rng.integers(1, 9))
    poses, radii, arena = _scene(rng, n, side=float(rng.uniform(2.0, 6.0)))
    if seed % 3 == 0:  # spread out, mostly contact-free
        poses[:, :2] = rng.uniform(0.2, arena.bounds[2] - 0.2, (n, 2))
    active = rng.random(n) > 0.1 if seed % 4 == 0 else None
    fast, c_fast = resolve_collisions(poses, radii, arena, active)
    dense, c_dense = resolve_collisions(poses, radii, arena, active, method="dense")
    culled, c_culled = resolve_collisions(poses, radii, arena, active, method="culled")
    assert _same(fast, dense) and _same(fast, culled)
    assert c_fast == c_dense == c_culled


def test_resolve_collisions_fast_path_covers_both_cases() -> None:
    """The seeded scenes above include contact-free ones (early exit) and ones with contacts."""
    clear = touching = 0
    for seed in range(60):
        rng = np.random.default_rng(100 + seed)
        n = int(rng.integers(1, 9))
        poses, radii, arena = _scene(rng, n, side=float(rng.uniform(2.0, 6.0)))
        if seed % 3 == 0:
            poses[:, :2] = rng.uniform(0.2, arena.bounds[2] - 0.2, (n, 2))
        _, contacts = resolve_collisions(poses, radii, arena)
        clear += int(_clear(poses[:, :2].copy(), radii, arena))
        touching += int(bool(contacts))
    assert clear >= 5 and touching >= 5


@pytest.mark.parametrize(
    ("dx", "expect_clear"),
    [(0.3, True), (2e-6, True), (5e-7, False), (0.0, False), (-1e-9, False), (-0.05, False)],
)
def test_clear_borderline_gaps(dx: float, expect_clear: bool) -> None:
    """Gaps just beyond / within CONTACT_TOL to a robot, circle, polygon and wall."""
    square = [(2.0, 2.0), (2.5, 2.0), (2.5, 2.5), (2.0, 2.5)]
    arena = make_arena((0.0, 0.0, 4.0, 4.0), [(1.0, 3.0, 0.2)], [square])
    r = 0.1
    cases = [
        np.array([[1.0, 1.0, 0.0], [1.0 + 2 * r + dx, 1.0, 0.0]]),  # robot - robot
        np.array([[1.0, 3.0 - 0.2 - r - dx, 0.0]]),  # robot - circle
        np.array([[2.0 - r - dx, 2.2, 0.0]]),  # robot - polygon edge
        np.array([[r + dx, 1.0, 0.0]]),  # robot - wall
    ]
    for poses in cases:
        radii = np.full(poses.shape[0], r)
        fast, c_fast = resolve_collisions(poses, radii, arena)
        dense, c_dense = resolve_collisions(poses, radii, arena, method="dense")
        assert _same(fast, dense) and c_fast == c_dense
    for poses in cases:
        assert _clear(poses[:, :2].copy(), np.full(poses.shape[0], r), arena) == expect_clear


def test_clear_rejects_nan() -> None:
    arena = make_arena((0.0, 0.0, 4.0, 4.0))
    assert not _clear(np.array([[np.nan, 1.0]]), np.array([0.1]), arena)
