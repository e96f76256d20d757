"""Vectorized, stateless 2-D ray casting against segments and circles.

A ray is an origin o (m) and a unit direction d; a hit is reported as the
distance t >= 0 (m) along the ray, ``inf`` where the ray misses.

Element-wise kernels (``segment_distance``, ``segment_distance_cols``,
``circle_distance`` and protocol.geometry's ``ray_circle_hits``) broadcast
their arguments; the sensors call them on their own array layouts.  Dense
kernels (``ray_segment_distance``, ``ray_circle_distance``) test every
ray against every target and return (M, S) / (M, C). Pair-wise kernels
(``*_pairs``) test row i of the rays against row i of the targets and return
(P,), so culled pair lists cost O(P) instead of O(M x C); reduce them per ray
with ``np.minimum.at``. Both families share one element-wise formula, so a
given (ray, target) pair yields bit-identical distances either way.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from protocol.geometry import ray_circle_hits

FloatArray = NDArray[np.float64]


def segment_distance(
    ox: FloatArray,
    oy: FloatArray,
    dx: FloatArray,
    dy: FloatArray,
    seg: FloatArray,
) -> FloatArray:
    """Element-wise ray/segment distance; ``seg`` has x0, y0, x1, y1 in its last axis.

    Solves o + t d = p0 + u (p1 - p0) for t >= 0, 0 <= u <= 1. Rays parallel
    to a segment (including collinear ones) miss it.
    """
    x0, y0 = seg[..., 0], seg[..., 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        return segment_distance_cols(ox, oy, dx, dy, x0, y0, seg[..., 2] - x0, seg[..., 3] - y0)


def segment_distance_cols(
    ox: FloatArray,
    oy: FloatArray,
    dx: FloatArray,
    dy: FloatArray,
    x0: FloatArray,
    y0: FloatArray,
    ex: FloatArray,
    ey: FloatArray,
) -> FloatArray:
    """``segment_distance`` with the segment given as start (x0, y0) and edge vector (ex, ey).

    Call under ``np.errstate(divide="ignore", invalid="ignore")``.
    """
    wx = x0 - ox
    wy = y0 - oy
    denom = dx * ey - dy * ex
    t = (wx * ey - wy * ex) / denom
    u = (wx * dy - wy * dx) / denom
    # denom == 0 (parallel) makes u +-inf or nan, which fails the u tests below.
    hit = (t >= 0.0) & (u >= 0.0) & (u <= 1.0)
    return np.where(hit, t, np.inf)


def circle_distance(
    ox: FloatArray,
    oy: FloatArray,
    dx: FloatArray,
    dy: FloatArray,
    circ: FloatArray,
) -> FloatArray:
    """Element-wise first boundary hit of a unit ray with a circle (x, y, r).

    0 if the origin is inside or on the circle; ``inf`` if the circle is
    missed or lies behind the origin.
    """
    r = circ[..., 2]
    with np.errstate(invalid="ignore", divide="ignore"):
        return ray_circle_hits(ox, oy, dx, dy, circ[..., 0], circ[..., 1], r * r)


def _check_rays(origins: FloatArray, directions: FloatArray) -> None:
    if origins.ndim != 2 or origins.shape[1] != 2:
        raise ValueError(f"origins must be (M, 2), got {origins.shape}")
    if directions.shape != origins.shape:
        raise ValueError(f"directions must match origins {origins.shape}, got {directions.shape}")


def ray_segment_distance(origins: FloatArray, directions: FloatArray, segments: FloatArray) -> FloatArray:
    """Distance (m) along each of M rays to each of S segments, (M, S), inf = miss.

    ``origins`` (M, 2), ``directions`` (M, 2) unit vectors, ``segments`` (S, 4)
    rows x0, y0, x1, y1.
    """
    o = np.asarray(origins, dtype=np.float64)
    d = np.asarray(directions, dtype=np.float64)
    s = np.asarray(segments, dtype=np.float64).reshape(-1, 4)
    _check_rays(o, d)
    return segment_distance(o[:, :1], o[:, 1:], d[:, :1], d[:, 1:], s[None, :, :])


def ray_circle_distance(origins: FloatArray, directions: FloatArray, circles: FloatArray) -> FloatArray:
    """Distance (m) along each of M rays to the first hit on each of C circles, (M, C).

    0 where the origin is inside a circle, inf where missed or behind.
    ``circles`` (C, 3) rows x, y, r; ``directions`` must be unit vectors.
    """
    o = np.asarray(origins, dtype=np.float64)
    d = np.asarray(directions, dtype=np.float64)
    c = np.asarray(circles, dtype=np.float64).reshape(-1, 3)
    _check_rays(o, d)
    return circle_distance(o[:, :1], o[:, 1:], d[:, :1], d[:, 1:], c[None, :, :])


def ray_segment_distance_pairs(origins: FloatArray, directions: FloatArray, segments: FloatArray) -> FloatArray:
    """Row-wise ray i vs segment i distance (m), (P,); inputs (P,2), (P,2), (P,4)."""
    o = np.asarray(origins, dtype=np.float64)
    d = np.asarray(directions, dtype=np.float64)
    s = np.asarray(segments, dtype=np.float64)
    _check_rays(o, d)
    if s.shape != (o.shape[0], 4):
        raise ValueError(f"segments must be ({o.shape[0]}, 4), got {s.shape}")
    return segment_distance(o[:, 0], o[:, 1], d[:, 0], d[:, 1], s)


def ray_circle_distance_pairs(origins: FloatArray, directions: FloatArray, circles: FloatArray) -> FloatArray:
    """Row-wise ray i vs circle i first-hit distance (m), (P,); inputs (P,2), (P,2), (P,3)."""
    o = np.asarray(origins, dtype=np.float64)
    d = np.asarray(directions, dtype=np.float64)
    c = np.asarray(circles, dtype=np.float64)
    _check_rays(o, d)
    if c.shape != (o.shape[0], 3):
        raise ValueError(f"circles must be ({o.shape[0]}, 3), got {c.shape}")
    return circle_distance(o[:, 0], o[:, 1], d[:, 0], d[:, 1], c)


def cast(
    origins: FloatArray,
    directions: FloatArray,
    segments: FloatArray,
    circles: FloatArray,
    max_range: float,
) -> FloatArray:
    """Nearest hit distance (m) per ray, (M,), clipped to ``max_range`` (= nothing hit)."""
    if not max_range > 0.0:
        raise ValueError(f"max_range must be > 0, got {max_range}")
    o = np.asarray(origins, dtype=np.float64)
    best = np.full(o.shape[0], float(max_range))
    s = np.asarray(segments, dtype=np.float64).reshape(-1, 4)
    c = np.asarray(circles, dtype=np.float64).reshape(-1, 3)
    if s.shape[0]:
        best = np.minimum(best, ray_segment_distance(o, directions, s).min(axis=1))
    if c.shape[0]:
        best = np.minimum(best, ray_circle_distance(o, directions, c).min(axis=1))
    return best
