"""The agent's model of its own IR ring: what a known disc would make it read.

Used by correction C1 (leader masking): a return whose distance matches the
predicted hit on the leader's body is the leader, not an obstacle.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from protocol import geometry
from protocol.messages import SensorSpec

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class SensorModel:
    """The IR ring as the agent knows it."""

    zeta: FloatArray
    sector_width: float
    range_m: float
    offsets: FloatArray


def sensor_model(spec: SensorSpec) -> SensorModel:
    """The agent's model of the ring of ``spec``."""
    return SensorModel(np.asarray(spec.zeta, dtype=float), spec.sector_width, spec.range_m, ray_offsets(spec))


def ray_offsets(spec: SensorSpec) -> FloatArray:
    """(n_sensors, rays) ray angles from the heading: the world's fan (protocol.geometry)."""
    return geometry.ray_offsets(spec.zeta, spec.sector_width, spec.rays_per_sensor)


def predicted_disc_readings(
    x: float,
    y: float,
    phi: float,
    radius: float,
    offsets: FloatArray,
    x_j: float,
    y_j: float,
    radius_j: float,
) -> FloatArray:
    """(n_sensors,) distance from the body surface to the disc (x_j, y_j, R_j); inf if missed.

    The rays start on the body surface, as the world's sensors cast them.
    """
    angles = phi + offsets
    dx, dy = np.cos(angles), np.sin(angles)
    ox, oy = radius * dx + x, radius * dy + y
    with np.errstate(invalid="ignore", divide="ignore"):
        t = geometry.ray_circle_hits(ox, oy, dx, dy, x_j, y_j, radius_j * radius_j)
    result: FloatArray = t.min(axis=1)
    return result
