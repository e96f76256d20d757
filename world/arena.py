"""Static arena geometry: rectangular walls, circle obstacles and polygons.

All lengths are in metres. Polygons are stored counter-clockwise.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

#: Number of wall segments; they come first in ``Arena.segments``.
N_WALLS = 4


def _signed_area(vertices: NDArray[np.float64]) -> float:
    """Shoelace signed area (m^2), positive for counter-clockwise vertices."""
    x, y = vertices[:, 0], vertices[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


class ArenaTables(NamedTuple):
    """Per-arena constants for the small-team kernels, contiguous and read-only.

    Values are copies of ``Arena`` columns (edge vectors: the same
    subtraction the kernels do), so kernels using them compute bit-identical
    results to kernels indexing the original arrays.
    """

    circle_x: NDArray[np.float64]  # (C,)
    circle_y: NDArray[np.float64]
    circle_r: NDArray[np.float64]
    bound_x: NDArray[np.float64]  # (P,) polygon bounding circles
    bound_y: NDArray[np.float64]
    bound_r: NDArray[np.float64]
    edge_polygon: NDArray[np.int64]  # (S - N_WALLS,) owning polygon of each edge
    wall_line: NDArray[np.float64]  # (4,) xmin, ymin, xmax, ymax: left, bottom, right, top wall lines
    segment_cols: NDArray[np.float64]  # (4, S) rows x0, y0, ex = x1 - x0, ey = y1 - y0
    circle_cols: NDArray[np.float64]  # (3, C) rows x, y, r
    bound_cols: NDArray[np.float64]  # (3, P) the same for polygon bounding circles


def _tables(
    circles: NDArray[np.float64],
    bounds: NDArray[np.float64],
    segments: NDArray[np.float64],
    owner: NDArray[np.int64],
    walls: NDArray[np.float64],
) -> ArenaTables:
    seg = np.stack([segments[:, 0], segments[:, 1], segments[:, 2] - segments[:, 0], segments[:, 3] - segments[:, 1]])
    circ, bnd = circles.T, bounds.T
    cols = [np.ascontiguousarray(a) for a in (*circles.T, *bounds.T, owner[N_WALLS:], walls, seg, circ, bnd)]
    for a in cols:
        a.setflags(write=False)
    return ArenaTables(*cols)


@dataclass(frozen=True, eq=False)
class Arena:
    """Walls, circles and polygons of one arena (immutable).

    ``bounds`` are the walls (xmin, ymin, xmax, ymax); ``circles`` is (C, 3)
    rows of (x, y, r); ``polygons`` holds (K, 2) vertex arrays (K >= 3),
    re-ordered counter-clockwise on construction.

    Derived (computed once):
      * ``segments`` (S, 4) rows x0, y0, x1, y1: the 4 walls (left x=xmin,
        bottom y=ymin, right x=xmax, top y=ymax) then every polygon edge.
      * ``segment_owner`` (S,): -1 for walls, k for an edge of polygon k.
      * ``polygon_bounds`` (P, 3): bounding circle (cx, cy, r) per polygon.
      * ``polygon_edge_start`` / ``polygon_edge_count`` (P,): row range of
        polygon k's edges in ``segments``.
    """

    bounds: tuple[float, float, float, float]
    circles: NDArray[np.float64]
    polygons: tuple[NDArray[np.float64], ...]
    segments: NDArray[np.float64] = field(init=False, repr=False)
    segment_owner: NDArray[np.int64] = field(init=False, repr=False)
    polygon_bounds: NDArray[np.float64] = field(init=False, repr=False)
    polygon_edge_start: NDArray[np.int64] = field(init=False, repr=False)
    polygon_edge_count: NDArray[np.int64] = field(init=False, repr=False)
    tables: ArenaTables = field(init=False, repr=False)

    def __post_init__(self) -> None:
        xmin, ymin, xmax, ymax = (float(b) for b in self.bounds)
        if not all(np.isfinite([xmin, ymin, xmax, ymax])):
            raise ValueError(f"arena bounds must be finite, got {self.bounds}")
        if not (xmin < xmax and ymin < ymax):
            raise ValueError(f"arena bounds need xmin < xmax and ymin < ymax, got {self.bounds}")
        circles = np.array(self.circles, dtype=np.float64).reshape(-1, 3)
        if not np.all(np.isfinite(circles)):
            raise ValueError("circle obstacles must have finite x, y, r")
        bad = np.flatnonzero(circles[:, 2] <= 0.0)
        if bad.size:
            raise ValueError(f"circle obstacle {int(bad[0])} has radius {circles[bad[0], 2]} <= 0")
        polys: list[NDArray[np.float64]] = []
        for k, poly in enumerate(self.polygons):
            v = np.array(poly, dtype=np.float64)
            if v.ndim != 2 or v.shape[1] != 2:
                raise ValueError(f"polygon {k} must be a (K, 2) vertex array")
            if v.shape[0] < 3:
                raise ValueError(f"polygon {k} has {v.shape[0]} vertices, needs >= 3")
            if not np.all(np.isfinite(v)):
                raise ValueError(f"polygon {k} has non-finite vertices")
            area = _signed_area(v)
            if abs(area) <= 1e-12:
                raise ValueError(f"polygon {k} is degenerate (zero area)")
            polys.append(v[::-1].copy() if area < 0 else v)
        circles.setflags(write=False)
        walls = np.array(
            [
                [xmin, ymin, xmin, ymax],
                [xmin, ymin, xmax, ymin],
                [xmax, ymin, xmax, ymax],
                [xmin, ymax, xmax, ymax],
            ]
        )
        edges = [np.hstack([v, np.roll(v, -1, axis=0)]) for v in polys]
        segments = np.vstack([walls, *edges]) if edges else walls
        counts = np.array([v.shape[0] for v in polys], dtype=np.int64)
        starts = N_WALLS + np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
        owner = np.concatenate([np.full(N_WALLS, -1, dtype=np.int64), np.repeat(np.arange(len(polys)), counts)]).astype(
            np.int64
        )
        pb = np.zeros((len(polys), 3))
        for k, v in enumerate(polys):
            c = v.mean(axis=0)
            pb[k, :2] = c
            pb[k, 2] = float(np.max(np.hypot(v[:, 0] - c[0], v[:, 1] - c[1])))
        for arr in (segments, owner, pb, counts, starts, *polys):
            arr.setflags(write=False)
        object.__setattr__(self, "bounds", (xmin, ymin, xmax, ymax))
        object.__setattr__(self, "circles", circles)
        object.__setattr__(self, "polygons", tuple(polys))
        object.__setattr__(self, "segments", segments)
        object.__setattr__(self, "segment_owner", owner)
        object.__setattr__(self, "polygon_bounds", pb)
        object.__setattr__(self, "polygon_edge_start", starts)
        object.__setattr__(self, "polygon_edge_count", counts)
        object.__setattr__(self, "tables", _tables(circles, pb, segments, owner, np.array([xmin, ymin, xmax, ymax])))

    @property
    def max_circle_radius(self) -> float:
        """Largest circle obstacle radius (m), 0 if there are none."""
        return float(self.circles[:, 2].max()) if self.circles.shape[0] else 0.0


def make_arena(
    bounds: tuple[float, float, float, float],
    circles: Sequence[tuple[float, float, float]] = (),
    polygons: Sequence[Sequence[tuple[float, float]]] = (),
) -> Arena:
    """Build a validated ``Arena``; raises ValueError naming what is wrong.

    ``bounds`` = (xmin, ymin, xmax, ymax) in m, ``circles`` = (x, y, r) rows,
    ``polygons`` = vertex lists of simple polygons (>= 3 vertices, any order).
    """
    if len(bounds) != 4:
        raise ValueError(f"bounds must be (xmin, ymin, xmax, ymax), got {bounds!r}")
    circ = np.array(circles, dtype=np.float64)
    if circ.size == 0:
        circ = np.zeros((0, 3))
    if circ.ndim != 2 or circ.shape[1] != 3:
        raise ValueError(f"circles must be (x, y, r) rows, got shape {circ.shape}")
    polys: list[NDArray[np.float64]] = []
    for k, p in enumerate(polygons):
        v = np.array(p, dtype=np.float64)
        if v.ndim != 2 or v.shape[1] != 2:
            raise ValueError(f"polygon {k} must be a sequence of (x, y) vertices")
        polys.append(v)
    b = (float(bounds[0]), float(bounds[1]), float(bounds[2]), float(bounds[3]))
    return Arena(bounds=b, circles=circ, polygons=tuple(polys))
