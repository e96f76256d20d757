"""agents/sensing.py: the step's few-sensor prediction is the whole ring's numpy prediction, to the bit."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agents.sensing import SensorModel, explained, predicted_disc_readings, predicted_hits, ray_offsets
from protocol.messages import SensorSpec

RING = SensorSpec(
    zeta=list(np.linspace(-math.pi / 2, math.pi / 2, 11)), sector_width=math.pi / 10, rays_per_sensor=5, range_m=0.8
)
ODD = SensorSpec(zeta=[-2.5, -0.6, 0.0, 0.6, 1.2, math.pi], sector_width=1.9, rays_per_sensor=4, range_m=1.0)


def model(spec: SensorSpec) -> SensorModel:
    return SensorModel(np.asarray(spec.zeta, dtype=float), spec.sector_width, spec.range_m, ray_offsets(spec))


def both(sensors: SensorModel, x: float, y: float, phi: float, radius: float, disc: tuple[float, float, float]) -> None:
    every = list(range(len(sensors.zeta)))
    whole = predicted_disc_readings(x, y, phi, radius, sensors.offsets, *disc)
    few = predicted_hits(x, y, phi, radius, sensors, every, *disc)
    assert few == whole.tolist(), (x, y, phi, radius, disc)
    some = every[1::3]
    assert predicted_hits(x, y, phi, radius, sensors, some, *disc) == whole[some].tolist()


@pytest.mark.parametrize("spec", [RING, ODD], ids=["ring", "odd"])
@pytest.mark.parametrize("seed", range(6))
def test_predicted_hits_are_the_numpy_prediction_bit_for_bit(spec: SensorSpec, seed: int) -> None:
    """Random discs around a robot: near, far, behind, overlapping its body, around its centre."""
    sensors = model(spec)
    rng = np.random.default_rng(seed)
    hits = 0
    for _ in range(400):
        x, y, phi = rng.uniform(-5, 5), rng.uniform(-5, 5), rng.uniform(-4 * math.pi, 4 * math.pi)
        radius, radius_j = rng.uniform(0.05, 0.2), rng.uniform(0.02, 0.5)
        bearing, distance = rng.uniform(-math.pi, math.pi), rng.uniform(0.0, 1.5)
        disc = (x + distance * math.cos(bearing), y + distance * math.sin(bearing), radius_j)
        both(sensors, x, y, phi, radius, disc)
        hits += int(np.isfinite(predicted_disc_readings(x, y, phi, radius, sensors.offsets, *disc)).any())
    assert hits > 100  # the discs are seen, not only missed


@pytest.mark.parametrize("spec", [RING, ODD], ids=["ring", "odd"])
def test_grazing_rays_are_cast_as_numpy_casts_them(spec: SensorSpec) -> None:
    """Discs whose edge lies on a ray, or a hair beside it: where a skipped ray would show."""
    sensors = model(spec)
    x, y, phi, radius = 0.3, -0.2, 0.7, 0.1
    for angle in sensors.offsets.ravel():
        ux, uy = math.cos(phi + angle), math.sin(phi + angle)
        for along in (0.05, 0.4, 1.0):
            for off in (-1e-7, -1e-12, 0.0, 1e-12, 1e-7, 1e-3):
                radius_j = 0.1
                side = radius_j + off  # the disc centre this far beside the ray's line
                cx = x + (radius + along) * ux - side * uy
                cy = y + (radius + along) * uy + side * ux
                both(sensors, x, y, phi, radius, (cx, cy, radius_j))


def test_explained_compares_each_reading_with_its_prediction() -> None:
    ir = [0.8, 0.31, 0.5, 0.2]
    assert explained(ir, [1, 2, 3], [0.3, math.inf, 0.26], 0.05) == {1}
    assert explained(ir, [], [], 0.05) == set()
