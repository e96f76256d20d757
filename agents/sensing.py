"""The agent's model of its own IR ring: what a known disc would make it read.

Used by correction C1 (leader masking): a return whose distance matches the
predicted hit on the leader's body is the leader, not an obstacle; and by
correction C8 (team-mate places), for a team-mate at its desired place.

``predicted_disc_readings`` predicts every sensor at once (numpy, the world's
formula); ``predicted_hits`` predicts only the sensors asked for, with plain
floats and the same formula, ray by ray, and skips the rays whose direction
cannot meet the disc: what a tick's step needs for its few sensors with a
return, without numpy's per-call cost on 11-element arrays.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from protocol import geometry
from protocol.messages import SensorSpec

FloatArray = NDArray[np.float64]

ANGLE_SLACK = 1e-9
"""rad: a ray is skipped only if it misses the disc by more than this angle, far beyond the
rounding of its hit test (about 1e-16), so that a skipped ray is one the formula misses too."""
VIEW_SLACK = 1e-6
"""rad: ``in_view``'s margin, wider than ANGLE_SLACK: a disc out of view in the robot's own
frame is out of view wherever the robot stands (a pose in the world rounds its bearing by
about 1e-14)."""


@dataclass(frozen=True, eq=False)
class SensorModel:
    """The IR ring as the agent knows it (one per run; equal only to itself).

    The fields after ``offsets`` are derived once from them, as plain floats: each
    sensor's mounting angle, its rays' angles from the heading, and how far its rays
    spread from its mounting angle.
    """

    zeta: FloatArray
    sector_width: float
    range_m: float
    offsets: FloatArray
    zeta_s: tuple[float, ...] = field(init=False, repr=False, compare=False)
    rays: tuple[tuple[float, ...], ...] = field(init=False, repr=False, compare=False)
    spread: tuple[float, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        offsets = np.asarray(self.offsets, dtype=float).reshape(len(self.zeta), -1)
        rays = tuple(tuple(float(a) for a in row) for row in offsets)
        zeta = tuple(float(z) for z in self.zeta)
        object.__setattr__(self, "zeta_s", zeta)
        object.__setattr__(self, "rays", rays)
        spread = tuple(max(abs(a - z) for a in row) for z, row in zip(zeta, rays, strict=True))
        object.__setattr__(self, "spread", spread)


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


def ray_hit(x: float, y: float, radius: float, angle: float, x_j: float, y_j: float, r2: float) -> float:
    """One ray of ``predicted_disc_readings`` in floats: from the body surface at ``angle``
    to the disc (x_j, y_j) of squared radius r2; 0 from inside it, inf if missed
    (protocol.geometry.ray_circle_hits, operation for operation)."""
    dx, dy = math.cos(angle), math.sin(angle)
    fx = radius * dx + x - x_j
    fy = radius * dy + y - y_j
    b = fx * dx + fy * dy
    c = fx * fx + fy * fy - r2
    if c <= 0.0:
        return 0.0
    disc = b * b - c
    if disc >= 0.0 and b < 0.0:
        return c / (math.sqrt(disc) - b)
    return math.inf


def predicted_hits(
    x: float,
    y: float,
    phi: float,
    radius: float,
    sensors: SensorModel,
    which: Sequence[int],
    x_j: float,
    y_j: float,
    radius_j: float,
) -> list[float]:
    """``predicted_disc_readings`` of the sensors ``which`` only, bit for bit.

    A ray from the body surface runs along a ray from the body's centre, so it can meet
    the disc only within asin(R_j / D) of the disc's bearing from the centre (D the
    centre distance); sensors and rays farther off read inf without being cast.
    """
    r2 = radius_j * radius_j
    centre = math.hypot(x_j - x, y_j - y)
    if centre <= radius_j:  # the body's centre inside the disc: cast every ray
        return [min(ray_hit(x, y, radius, phi + a, x_j, y_j, r2) for a in sensors.rays[s]) for s in which]
    psi = math.atan2(y_j - y, x_j - x)
    reach = math.asin(radius_j / centre) + ANGLE_SLACK
    out = []
    for s in which:
        best = math.inf
        if abs(math.remainder(phi + sensors.zeta_s[s] - psi, math.tau)) <= reach + sensors.spread[s]:
            for a in sensors.rays[s]:
                if abs(math.remainder(phi + a - psi, math.tau)) <= reach:
                    hit = ray_hit(x, y, radius, phi + a, x_j, y_j, r2)
                    if hit < best:
                        best = hit
        out.append(best)
    return out


def in_view(sensors: SensorModel, x: float, y: float, radius_j: float) -> bool:
    """Whether any ray of the ring could meet the disc (x, y, R_j) given in the robot's own frame
    (x ahead, y to the left, from its centre): the angular test of ``predicted_hits`` for every
    sensor, with VIEW_SLACK."""
    centre = math.hypot(x, y)
    if centre <= radius_j:
        return True
    psi = math.atan2(y, x)
    reach = math.asin(radius_j / centre) + VIEW_SLACK
    return any(
        abs(math.remainder(zeta - psi, math.tau)) <= reach + spread
        for zeta, spread in zip(sensors.zeta_s, sensors.spread, strict=True)
    )


def explained(
    ir_m: Sequence[float] | FloatArray, which: Sequence[int], predicted: Sequence[float], tolerance: float
) -> set[int]:
    """The sensors of ``which`` whose reading lies within ``tolerance`` of its prediction
    (``predicted``, one per sensor of ``which``)."""
    return {s for s, hit in zip(which, predicted, strict=True) if abs(ir_m[s] - hit) <= tolerance}
