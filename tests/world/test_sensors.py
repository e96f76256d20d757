"""IR sensor model: analytic readings, sector minimum, dense/culled agreement, noise."""

from __future__ import annotations

import numpy as np
import pytest

from world.arena import Arena, make_arena
from world.sensors import SensorLayout, read_ir

R = 0.1
MAX = 0.8


def _layout(rays: int = 5, noise: float = 0.0) -> SensorLayout:
    return SensorLayout(np.linspace(-np.pi / 2, np.pi / 2, 11), np.pi / 10, rays, MAX, noise)


def _open_arena(**kw: object) -> Arena:
    return make_arena((-10.0, -10.0, 10.0, 10.0), **kw)  # type: ignore[arg-type]


FRONT, LEFT, RIGHT = 5, 10, 0


@pytest.mark.parametrize("method", ["dense", "culled"])
def test_front_wall(method: str) -> None:
    arena = make_arena((-5.0, -5.0, 0.5, 5.0))
    out = read_ir(np.array([[0.0, 0.0, 0.0]]), np.array([R]), _layout(), arena, method=method)  # type: ignore[arg-type]
    assert out.shape == (1, 11)
    assert out[0, FRONT] == pytest.approx(0.5 - R, abs=1e-12)
    assert out[0, LEFT] == MAX and out[0, RIGHT] == MAX


@pytest.mark.parametrize("method", ["dense", "culled"])
def test_circle_robot_polygon_ahead(method: str) -> None:
    layout = _layout()
    radii = np.array([R])
    pose = np.array([[0.0, 0.0, 0.0]])
    circle = _open_arena(circles=[(1.0, 0.0, 0.2)])
    out = read_ir(pose, radii, layout, circle, method=method)  # type: ignore[arg-type]
    assert out[0, FRONT] == pytest.approx(1.0 - 0.2 - R, abs=1e-12)
    square = _open_arena(polygons=[[(0.6, -0.3), (1.0, -0.3), (1.0, 0.3), (0.6, 0.3)]])
    out = read_ir(pose, radii, layout, square, method=method)  # type: ignore[arg-type]
    assert out[0, FRONT] == pytest.approx(0.6 - R, abs=1e-12)
    two = np.array([[0.0, 0.0, 0.0], [0.6, 0.0, np.pi]])
    out = read_ir(two, np.array([R, R]), layout, _open_arena(), method=method)  # type: ignore[arg-type]
    assert out[0, FRONT] == pytest.approx(0.6 - 2 * R, abs=1e-12)
    assert out[1, FRONT] == pytest.approx(0.6 - 2 * R, abs=1e-12)


@pytest.mark.parametrize("method", ["dense", "culled"])
def test_side_sensors_see_robot_abeam(method: str) -> None:
    heading = 0.3
    left = [0.5 * np.cos(heading + np.pi / 2), 0.5 * np.sin(heading + np.pi / 2)]
    right = [0.4 * np.cos(heading - np.pi / 2), 0.4 * np.sin(heading - np.pi / 2)]
    poses = np.array([[0.0, 0.0, heading], [*left, 0.0], [*right, 1.0]])
    out = read_ir(poses, np.full(3, R), _layout(), _open_arena(), method=method)  # type: ignore[arg-type]
    assert out[0, LEFT] == pytest.approx(0.5 - 2 * R, abs=1e-12)
    assert out[0, RIGHT] == pytest.approx(0.4 - 2 * R, abs=1e-12)
    assert out[0, FRONT] == MAX


def test_nothing_in_range_and_own_body_ignored() -> None:
    out = read_ir(np.array([[0.0, 0.0, 1.0]]), np.array([R]), _layout(), _open_arena())
    assert np.all(out == MAX)


def test_origin_inside_circle_reads_zero() -> None:
    arena = _open_arena(circles=[(0.15, 0.0, 0.1)])
    out = read_ir(np.array([[0.0, 0.0, 0.0]]), np.array([R]), _layout(), arena)
    assert out[0, FRONT] == 0.0


def test_sector_minimum_off_centre_ray() -> None:
    layout = SensorLayout(np.array([0.0]), np.pi / 10, 5, MAX)
    off = layout.ray_offsets()
    assert off == pytest.approx(np.array([[-np.pi / 20, -np.pi / 40, 0.0, np.pi / 40, np.pi / 20]]))
    a = np.pi / 40  # second ray from the left passes through the small circle's centre
    arena = _open_arena(circles=[(0.5 * np.cos(a), 0.5 * np.sin(a), 0.01)])
    pose, radii = np.array([[0.0, 0.0, 0.0]]), np.array([R])
    out = read_ir(pose, radii, layout, arena)
    assert out[0, 0] == pytest.approx(0.5 - R - 0.01, abs=1e-12)
    centre_only = SensorLayout(np.array([0.0]), np.pi / 10, 1, MAX)
    assert centre_only.ray_offsets().tolist() == [[0.0]]
    assert read_ir(pose, radii, centre_only, arena)[0, 0] == MAX


def test_inactive_robot_is_invisible() -> None:
    poses = np.array([[0.0, 0.0, 0.0], [0.5, 0.0, 0.0]])
    radii = np.full(2, R)
    seen = read_ir(poses, radii, _layout(), _open_arena())
    hidden = read_ir(poses, radii, _layout(), _open_arena(), active=np.array([True, False]))
    assert seen[0, FRONT] == pytest.approx(0.3, abs=1e-12)
    assert hidden[0, FRONT] == MAX


def _random_scene(rng: np.random.Generator, n: int, n_circ: int) -> tuple[np.ndarray, np.ndarray, Arena]:
    side = max(6.0, 2.0 * np.sqrt(n))
    circles = [
        (float(x), float(y), float(r))
        for x, y, r in zip(
            rng.uniform(0, side, n_circ), rng.uniform(0, side, n_circ), rng.uniform(0.05, 0.5, n_circ), strict=True
        )
    ]
    polygons = []
    for _ in range(3):
        cx, cy = rng.uniform(1, side - 1, 2)
        k = int(rng.integers(3, 7))
        ang = np.sort(rng.uniform(0, 2 * np.pi, k))
        rad = rng.uniform(0.2, 0.8, k)
        polygons.append([(cx + r * np.cos(t), cy + r * np.sin(t)) for r, t in zip(rad, ang, strict=True)])
    arena = make_arena((0.0, 0.0, side, side), circles, polygons)
    poses = np.column_stack(
        [rng.uniform(0.1, side - 0.1, n), rng.uniform(0.1, side - 0.1, n), rng.uniform(-np.pi, np.pi, n)]
    )
    radii = rng.uniform(0.08, 0.12, n)
    return poses, radii, arena


@pytest.mark.parametrize(("seed", "n", "n_circ"), [(0, 2, 5), (1, 6, 10), (2, 40, 30), (3, 300, 200)])
def test_dense_and_culled_agree(seed: int, n: int, n_circ: int) -> None:
    rng = np.random.default_rng(seed)
    poses, radii, arena = _random_scene(rng, n, n_circ)
    active = rng.random(n) > 0.2
    layout = _layout()
    dense = read_ir(poses, radii, layout, arena, active=active, method="dense")
    culled = read_ir(poses, radii, layout, arena, active=active, method="culled")
    assert np.array_equal(dense, culled)
    assert np.any(dense < MAX)
    assert np.all((dense >= 0.0) & (dense <= MAX))


def test_noise_reproducible_and_bounded() -> None:
    rng = np.random.default_rng(5)
    poses, radii, arena = _random_scene(rng, 20, 20)
    layout = _layout(noise=0.05)
    a = read_ir(poses, radii, layout, arena, rng=np.random.default_rng(1))
    b = read_ir(poses, radii, layout, arena, rng=np.random.default_rng(1))
    c = read_ir(poses, radii, layout, arena, rng=np.random.default_rng(2))
    clean = read_ir(poses, radii, layout, arena)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)
    assert not np.array_equal(a, clean)
    assert np.all((a >= 0.0) & (a <= MAX))
    quiet = read_ir(poses, radii, _layout(), arena, rng=np.random.default_rng(1))
    assert np.array_equal(quiet, clean)


def test_layout_and_input_validation() -> None:
    with pytest.raises(ValueError, match="rays_per_sensor"):
        SensorLayout(np.array([0.0]), 0.1, 0, MAX)
    with pytest.raises(ValueError, match="max_range"):
        SensorLayout(np.array([0.0]), 0.1, 3, -1.0)
    with pytest.raises(ValueError, match="noise_std"):
        SensorLayout(np.array([0.0]), 0.1, 3, MAX, -0.1)
    with pytest.raises(ValueError, match="poses"):
        read_ir(np.zeros((2, 2)), np.full(2, R), _layout(), _open_arena())
    with pytest.raises(ValueError, match="radii"):
        read_ir(np.zeros((2, 3)), np.full(3, R), _layout(), _open_arena())
    with pytest.raises(ValueError, match="method"):
        read_ir(np.zeros((1, 3)), np.full(1, R), _layout(), _open_arena(), method="fast")  # type: ignore[arg-type]
