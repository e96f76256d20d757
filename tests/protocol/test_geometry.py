"""protocol/geometry.py: the one place for the geometry the agents and the world share."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agents.sensing import predicted_disc_readings
from agents.sensing import ray_offsets as agent_ray_offsets
from protocol.geometry import concat_ranges, ray_offsets, wrap, wrap_angles
from protocol.messages import SensorSpec
from world.arena import make_arena
from world.sensors import SensorLayout, read_ir

SPEC = SensorSpec(zeta=[-1.2, -0.6, 0.0, 0.6, 1.2, math.pi], sector_width=0.5, rays_per_sensor=5, range_m=1.0)


def test_the_agent_and_the_world_cast_the_same_rays() -> None:
    layout = SensorLayout(np.asarray(SPEC.zeta), SPEC.sector_width, SPEC.rays_per_sensor, SPEC.range_m)
    assert np.array_equal(agent_ray_offsets(SPEC), layout.ray_offsets())
    offsets = ray_offsets([0.0, 1.0], 0.4, 3)
    assert offsets.tolist() == [[-0.2, 0.0, 0.2], [0.8, 1.0, 1.2]]
    assert ray_offsets([0.5], 0.4, 1).tolist() == [[0.5]]


@pytest.mark.parametrize("seed", range(20))
def test_the_agents_prediction_of_a_disc_is_the_worlds_reading_to_the_bit(seed: int) -> None:
    """What correction C1 relies on: the leader's return equals its prediction exactly."""
    rng = np.random.default_rng(seed)
    me = np.array([0.0, 0.0, rng.uniform(-math.pi, math.pi)])
    bearing, gap = rng.uniform(-math.pi, math.pi), rng.uniform(0.22, 0.9)
    other = np.array([gap * math.cos(bearing), gap * math.sin(bearing), 0.0])
    radii = np.array([0.1, rng.uniform(0.05, 0.15)])
    layout = SensorLayout(np.asarray(SPEC.zeta), SPEC.sector_width, SPEC.rays_per_sensor, SPEC.range_m)
    arena = make_arena((-50.0, -50.0, 50.0, 50.0))  # walls out of range
    read = read_ir(np.stack([me, other]), radii, layout, arena, method="dense")[0]
    predicted = predicted_disc_readings(
        me[0], me[1], me[2], radii[0], layout.ray_offsets(), other[0], other[1], radii[1]
    )
    seen = predicted < SPEC.range_m
    assert np.array_equal(read[seen], predicted[seen])
    assert np.all(read[~seen] == SPEC.range_m)


def test_wrap_is_the_same_for_a_scalar_and_an_array() -> None:
    angles = np.array([0.0, math.pi, -math.pi, 3 * math.pi, -3 * math.pi, 7.0, -1e-20, 1e6])
    wrapped = wrap_angles(angles)
    assert wrapped[1] == wrapped[2] == math.pi
    assert np.all((wrapped > -math.pi) & (wrapped <= math.pi))
    assert np.allclose(wrapped, [wrap(float(a)) for a in angles], atol=1e-9)


def test_concat_ranges() -> None:
    group, values = concat_ranges(np.array([3, 10, 0]), np.array([2, 0, 3]))
    assert group.tolist() == [0, 0, 2, 2, 2]
    assert values.tolist() == [3, 4, 0, 1, 2]
