"""The agent's model of its own IR ring: what a known disc would make it read.

Used by correction C1 (leader masking): a return whose distance matches the
predicted hit on the leader's body is the leader, not an obstacle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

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
    return SensorModel(np.asarray(spec.zeta, dtype=float), spec.sector_width, spec.range_m,
                       ray_offsets(spec))


def ray_offsets(spec: SensorSpec) -> FloatArray:
    """(n_sensors, rays) ray angles from the heading, spread evenly over each sector."""
    zeta = np.asarray(spec.zeta, dtype=float)
    k = spec.rays_per_sensor
    spread = (
        np.zeros(1) if k == 1
        else np.linspace(-spec.sector_width / 2, spec.sector_width / 2, k)
    )
    result: FloatArray = zeta[:, None] + spread[None, :]
    return result


def predicted_disc_readings(
    x: float, y: float, phi: float, radius: float, offsets: FloatArray,
    x_j: float, y_j: float, radius_j: float,
) -> FloatArray:
    """(n_sensors,) distance from the body surface to the disc (x_j, y_j, R_j); inf if missed."""
    angles = phi + offsets
    dx, dy = np.cos(angles), np.sin(angles)
    ox, oy = x + radius * dx, y + radius * dy
    fx, fy = ox - x_j, oy - y_j
    b = fx * dx + fy * dy
    c = fx * fx + fy * fy - radius_j * radius_j
    disc = b * b - c
    with np.errstate(invalid="ignore"):
        t = -b - np.sqrt(disc)
    t = np.where((disc >= 0) & (t >= 0), t, math.inf)
    t = np.where(c <= 0, 0.0, t)
    result: FloatArray = t.min(axis=1)
    return result
