"""Geometry shared by the agents and the world: angles, the IR ring's rays, a ray's hit on a disc.

The agent predicts what its IR ring reads of its leader's body (correction
C1) with the same ray fan and the same ray/circle formula as the world's
sensors, so that a leader's return and its prediction agree to the bit.
Pure numpy: angles in radians, lengths in metres.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


def wrap(angle: float) -> float:
    """An angle wrapped to (-pi, pi] (IEEE remainder: exact)."""
    wrapped = math.remainder(angle, math.tau)
    return math.pi if wrapped == -math.pi else wrapped


def wrap_angles(angles: ArrayLike) -> FloatArray:
    """Angles wrapped to (-pi, pi], element-wise."""
    a = np.pi - np.mod(np.pi - np.asarray(angles, dtype=np.float64), 2.0 * np.pi)
    result: FloatArray = np.where(a <= -np.pi, a + 2.0 * np.pi, a)
    return result


def ray_offsets(zeta: ArrayLike, sector_width: float, rays_per_sensor: int) -> FloatArray:
    """(n_sensors, rays_per_sensor) ray angles from the heading: each sensor's fan.

    The rays of sensor s spread evenly over [zeta_s - w/2, zeta_s + w/2]; one
    ray lies at zeta_s.
    """
    z = np.asarray(zeta, dtype=np.float64).reshape(-1)
    spread = (
        np.zeros(1) if rays_per_sensor == 1 else np.linspace(-0.5 * sector_width, 0.5 * sector_width, rays_per_sensor)
    )
    result: FloatArray = z[:, None] + spread[None, :]
    return result


def ray_circle_hits(
    ox: FloatArray,
    oy: FloatArray,
    dx: FloatArray,
    dy: FloatArray,
    cx: FloatArray | float,
    cy: FloatArray | float,
    r2: FloatArray | float,
) -> FloatArray:
    """Element-wise distance along unit rays (o, d) to their first hit on circles (c, r^2).

    0 if the origin is inside or on the circle; ``inf`` if the circle is missed
    or lies behind.  Call under ``np.errstate(invalid="ignore", divide="ignore")``.
    """
    fx = ox - cx
    fy = oy - cy
    b = fx * dx + fy * dy
    c = fx * fx + fy * fy - r2
    disc = b * b - c
    # Near root written as c / (far root): no cancellation when the hit is close.
    t = c / (np.sqrt(disc) - b)
    t = np.where((disc >= 0.0) & (b < 0.0), t, np.inf)
    result: FloatArray = np.where(c <= 0.0, 0.0, t)
    return result


def concat_ranges(starts: IntArray, counts: IntArray) -> tuple[IntArray, IntArray]:
    """The ranges [s, s + c) concatenated: (index of its range, value) per element."""
    group = np.repeat(np.arange(starts.shape[0]), counts)
    first = np.cumsum(counts) - counts
    values = starts[group] + (np.arange(group.shape[0]) - first[group])
    return group.astype(np.int64), values.astype(np.int64)
