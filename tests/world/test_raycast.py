"""Ray-casting kernels and arena construction."""

from __future__ import annotations

import numpy as np
import pytest

from world.arena import make_arena
from world.raycast import (
    cast,
    ray_circle_distance,
    ray_circle_distance_pairs,
    ray_segment_distance,
    ray_segment_distance_pairs,
)


def _ray(x: float, y: float, ang: float) -> tuple[np.ndarray, np.ndarray]:
    return np.array([[x, y]]), np.array([[np.cos(ang), np.sin(ang)]])


def test_segment_perpendicular_hit() -> None:
    o, d = _ray(0.0, 0.0, 0.0)
    t = ray_segment_distance(o, d, np.array([[0.5, -1.0, 0.5, 1.0]]))
    assert t.shape == (1, 1)
    assert t[0, 0] == pytest.approx(0.5, abs=1e-15)


def test_segment_oblique_hit() -> None:
    o, d = _ray(0.0, 0.0, np.pi / 4)
    t = ray_segment_distance(o, d, np.array([[1.0, -5.0, 1.0, 5.0]]))
    assert t[0, 0] == pytest.approx(np.sqrt(2.0), rel=1e-14)


@pytest.mark.parametrize(
    "seg",
    [
        [0.5, 0.2, 0.5, 1.0],  # beside the ray (u > 1 / u < 0)
        [-0.5, -1.0, -0.5, 1.0],  # behind the origin
        [0.0, 1.0, 2.0, 1.0],  # parallel
    ],
)
def test_segment_misses(seg: list[float]) -> None:
    o, d = _ray(0.0, 0.0, 0.0)
    assert np.isinf(ray_segment_distance(o, d, np.array([seg]))[0, 0])


def test_circle_hit_and_away_and_inside() -> None:
    circles = np.array([[1.0, 0.0, 0.2]])
    o = np.array([[0.0, 0.0], [0.0, 0.0], [0.9, 0.0], [0.0, 0.0]])
    d = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, 1.0]])
    t = ray_circle_distance(o, d, circles)[:, 0]
    assert t[0] == pytest.approx(0.8, abs=1e-15)
    assert np.isinf(t[1])  # pointing away
    assert t[2] == 0.0  # origin inside
    assert np.isinf(t[3])  # passes beside


def test_circle_tangent_and_offset_chord() -> None:
    circles = np.array([[2.0, 0.1, 0.2]])
    o, d = _ray(0.0, 0.0, 0.0)
    # chord at offset 0.1 from centre: first hit at 2 - sqrt(0.04 - 0.01)
    t = ray_circle_distance(o, d, circles)[0, 0]
    assert t == pytest.approx(2.0 - np.sqrt(0.03), rel=1e-13)


def test_pairs_match_dense_bitwise() -> None:
    rng = np.random.default_rng(3)
    m = 200
    o = rng.uniform(-2, 2, (m, 2))
    a = rng.uniform(-np.pi, np.pi, m)
    d = np.column_stack([np.cos(a), np.sin(a)])
    circles = np.column_stack([rng.uniform(-2, 2, (m, 2)), rng.uniform(0.05, 1.0, m)])
    segs = rng.uniform(-2, 2, (m, 4))
    dense_c = ray_circle_distance(o, d, circles)
    dense_s = ray_segment_distance(o, d, segs)
    assert np.array_equal(np.diag(dense_c), ray_circle_distance_pairs(o, d, circles))
    assert np.array_equal(np.diag(dense_s), ray_segment_distance_pairs(o, d, segs))
    assert np.isfinite(dense_c).any() and np.isinf(dense_c).any()


def test_cast_clips_to_max_range() -> None:
    o = np.array([[0.0, 0.0], [0.0, 0.0], [0.0, 0.0]])
    d = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0]])
    segs = np.array([[0.5, -1.0, 0.5, 1.0]])
    circles = np.array([[0.0, 0.3, 0.1], [-5.0, 0.0, 0.1]])
    out = cast(o, d, segs, circles, max_range=0.8)
    assert out == pytest.approx([0.5, 0.2, 0.8], abs=1e-15)
    empty = cast(o, d, np.zeros((0, 4)), np.zeros((0, 3)), 0.8)
    assert np.all(empty == 0.8)


def test_kernel_validation() -> None:
    with pytest.raises(ValueError, match="directions"):
        ray_segment_distance(np.zeros((2, 2)), np.zeros((3, 2)), np.zeros((1, 4)))
    with pytest.raises(ValueError, match="circles"):
        ray_circle_distance_pairs(np.zeros((2, 2)), np.zeros((2, 2)), np.zeros((3, 3)))
    with pytest.raises(ValueError, match="max_range"):
        cast(np.zeros((1, 2)), np.ones((1, 2)), np.zeros((0, 4)), np.zeros((0, 3)), 0.0)


def test_arena_derived_geometry() -> None:
    tri_cw = [(0.0, 0.0), (0.0, 1.0), (1.0, 0.0)]
    arena = make_arena((-2.0, -2.0, 3.0, 2.0), [(1.0, 1.0, 0.2)], [tri_cw])
    assert arena.segments.shape == (7, 4)
    assert arena.segment_owner.tolist() == [-1, -1, -1, -1, 0, 0, 0]
    v = arena.polygons[0]
    area = 0.5 * np.sum(v[:, 0] * np.roll(v[:, 1], -1) - np.roll(v[:, 0], -1) * v[:, 1])
    assert area > 0  # stored counter-clockwise
    cx, cy, r = arena.polygon_bounds[0]
    assert np.all(np.hypot(v[:, 0] - cx, v[:, 1] - cy) <= r + 1e-12)
    empty = make_arena((0.0, 0.0, 1.0, 1.0), [], [])
    assert empty.circles.shape == (0, 3) and empty.polygon_bounds.shape == (0, 3)


@pytest.mark.parametrize(
    ("bounds", "circles", "polygons", "match"),
    [
        ((1.0, 0.0, 0.0, 1.0), [], [], "xmin < xmax"),
        ((0.0, 0.0, 1.0, 1.0), [(0.5, 0.5, 0.0)], [], "radius"),
        ((0.0, 0.0, 1.0, 1.0), [], [[(0.0, 0.0), (1.0, 1.0)]], "vertices"),
        ((0.0, 0.0, 1.0, 1.0), [], [[(0.0, 0.0), (1.0, 1.0), (2.0, 2.0)]], "degenerate"),
        ((0.0, 0.0, 1.0, 1.0), [(0.5, 0.5)], [], "circles"),
    ],
)
def test_make_arena_validation(
    bounds: tuple[float, float, float, float],
    circles: list[tuple[float, ...]],
    polygons: list[list[tuple[float, float]]],
    match: str,
) -> None:
    with pytest.raises(ValueError, match=match):
        make_arena(bounds, circles, polygons)  # type: ignore[arg-type]
