"""Time one world step (read_ir + step_unicycle + resolve_collisions).

Run: .venv/bin/python benchmarks/bench_world.py  (prints median and p90, ms;
then, for a 6-robot team, read_ir and resolve_collisions medians in us).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from world.arena import Arena, make_arena  # noqa: E402
from world.physics import resolve_collisions, step_unicycle  # noqa: E402
from world.sensors import SensorLayout, read_ir  # noqa: E402

R = 0.1
DT = 0.05
V_MAX = 0.3


def scene(n: int, n_circ: int, seed: int) -> tuple[NDArray[np.float64], Arena]:
    """Seeded robots and circles (r 0.1-0.5 m) placed without overlaps, side sqrt(n)*2 m (>= 10)."""
    rng = np.random.default_rng(seed)
    side = max(10.0, 2.0 * np.sqrt(n))
    circles: list[tuple[float, float, float]] = []
    while len(circles) < n_circ:
        x, y = rng.uniform(0.5, side - 0.5, 2)
        r = float(rng.uniform(0.1, 0.5))
        if all(np.hypot(x - cx, y - cy) > r + cr + 0.3 for cx, cy, cr in circles):
            circles.append((float(x), float(y), r))
    arena = make_arena((0.0, 0.0, side, side), circles, [])
    c = arena.circles
    pts: list[NDArray[np.float64]] = []
    while len(pts) < n:
        p = rng.uniform(R, side - R, 2)
        if c.shape[0] and np.any(np.hypot(*(c[:, :2] - p).T) < c[:, 2] + R):
            continue
        if pts and np.min(np.hypot(*(np.array(pts) - p).T)) < 2 * R:
            continue
        pts.append(p)
    poses = np.column_stack([np.array(pts), rng.uniform(-np.pi, np.pi, n)])
    return poses, arena


def bench(n: int, n_circ: int, steps: int) -> tuple[float, float, float, float]:
    """Median and p90 (ms) of a full step and of read_ir alone."""
    poses, arena = scene(n, n_circ, seed=n)
    layout = SensorLayout(np.linspace(-np.pi / 2, np.pi / 2, 11), np.pi / 10, 5, 0.8, 0.01)
    radii = np.full(n, R)
    rng = np.random.default_rng(0)
    full, ir_t = [], []
    for _ in range(steps):
        v = rng.uniform(0.0, V_MAX, n)
        w = rng.uniform(-1.0, 1.0, n)
        t0 = time.perf_counter()
        read_ir(poses, radii, layout, arena, rng)
        t1 = time.perf_counter()
        poses, _ = resolve_collisions(step_unicycle(poses, v, w, DT), radii, arena)
        t2 = time.perf_counter()
        full.append(t2 - t0)
        ir_t.append(t1 - t0)
    f, i = np.array(full) * 1e3, np.array(ir_t) * 1e3
    return (float(np.median(f)), float(np.percentile(f, 90)), float(np.median(i)), float(np.percentile(i, 90)))


def _median_us(fn: Callable[[], object], calls: int) -> float:
    times = []
    for _ in range(calls):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times)) * 1e6


def bench_small(n_circ: int, calls: int = 3000) -> tuple[float, float, float]:
    """Median (us) for 6 robots: read_ir, resolve_collisions without and with a contact."""
    poses, arena = scene(6, n_circ, seed=6)
    layout = SensorLayout(np.linspace(-np.pi / 2, np.pi / 2, 11), np.pi / 10, 5, 0.8, 0.01)
    radii = np.full(6, R)
    rng = np.random.default_rng(0)
    alive = np.ones(6, dtype=bool)
    touching = poses.copy()  # robot 1 overlaps robot 0 by 0.05 m, as after a step into it
    side = arena.bounds[2]
    touching[1, :2] = touching[0, :2] + (0.15 if touching[0, 0] < side / 2 else -0.15, 0.0)
    _, contacts = resolve_collisions(touching, radii, arena)
    assert contacts, "the contact case must have a contact"
    return (
        _median_us(lambda: read_ir(poses, radii, layout, arena, rng, alive), calls),
        _median_us(lambda: resolve_collisions(poses, radii, arena, alive), calls),
        _median_us(lambda: resolve_collisions(touching, radii, arena, alive), calls),
    )


def main() -> None:
    print(f"{'robots':>7} {'circles':>8} {'step med ms':>12} {'step p90 ms':>12} {'ir med ms':>10} {'ir p90 ms':>10}")
    for n, n_circ, steps in ((6, 10, 2000), (100, 200, 300), (1000, 200, 100)):
        med, p90, imed, ip90 = bench(n, n_circ, steps)
        print(f"{n:>7} {n_circ:>8} {med:>12.3f} {p90:>12.3f} {imed:>10.3f} {ip90:>10.3f}")
    print()
    print(f"{'robots':>7} {'circles':>8} {'read_ir us':>11} {'resolve us':>11} {'resolve+contact us':>19}")
    for n_circ in (0, 10, 20):
        ir, clear, contact = bench_small(n_circ)
        print(f"{6:>7} {n_circ:>8} {ir:>11.1f} {clear:>11.1f} {contact:>19.1f}")


if __name__ == "__main__":
    main()
