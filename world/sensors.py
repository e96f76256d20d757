"""IR distance sensors: sector sensors made of a fan of rays, read from the body surface.

Each sensor reading (m) is the minimum over its rays of the distance from the
robot's body surface (ray origin = centre + R * direction) to the first wall,
polygon edge, circle obstacle or other active robot disc, clipped to
``max_range`` (``max_range`` = nothing sensed).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from typing import Literal

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from protocol.geometry import concat_ranges, ray_circle_hits, ray_offsets
from world.arena import N_WALLS, Arena
from world.raycast import circle_distance, segment_distance, segment_distance_cols

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: Dense path is used when rays x targets is at most this many elements
#: ("auto" then runs it on the targets left by ``_small_best``).
DENSE_LIMIT = 40_000
#: Extra cull radius (m) so culling can never drop a hit within range.
_CULL_SLACK = 1e-9
#: Pose columns matching ``ArenaTables.wall_line`` (x, y, x, y).
_WALL_AXIS = np.array([0, 1, 0, 1])


@dataclass(frozen=True, eq=False)
class SensorLayout:
    """Geometry of a robot's IR sensor ring.

    ``zeta`` (n_sensors,) mounting angles (rad) relative to the heading;
    ``sector_width`` (rad) angular width of each sensor; ``rays_per_sensor``
    rays spread evenly over [zeta - w/2, zeta + w/2] (1 ray -> at zeta);
    ``max_range`` (m) measured from the body surface; ``noise_std`` (m)
    additive Gaussian noise per reading.
    """

    zeta: FloatArray
    sector_width: float
    rays_per_sensor: int
    max_range: float
    noise_std: float = 0.0
    _offsets: FloatArray = field(init=False, repr=False)
    _ray_major: FloatArray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        zeta = np.array(self.zeta, dtype=np.float64).reshape(-1)
        if zeta.size == 0 or not np.all(np.isfinite(zeta)):
            raise ValueError("zeta must be a non-empty array of finite angles (rad)")
        if not (np.isfinite(self.sector_width) and self.sector_width >= 0.0):
            raise ValueError(f"sector_width must be >= 0 rad, got {self.sector_width}")
        if int(self.rays_per_sensor) != self.rays_per_sensor or self.rays_per_sensor < 1:
            raise ValueError(f"rays_per_sensor must be an int >= 1, got {self.rays_per_sensor}")
        if not (np.isfinite(self.max_range) and self.max_range > 0.0):
            raise ValueError(f"max_range must be > 0 m, got {self.max_range}")
        if not (np.isfinite(self.noise_std) and self.noise_std >= 0.0):
            raise ValueError(f"noise_std must be >= 0 m, got {self.noise_std}")
        n = int(self.rays_per_sensor)
        offsets = ray_offsets(zeta, float(self.sector_width), n)
        # (1, k) with k = r * n_sensors + s: the ray order used by read_ir
        ray_major = np.ascontiguousarray(offsets.T.reshape(1, -1))
        for a in (zeta, offsets, ray_major):
            a.setflags(write=False)
        object.__setattr__(self, "zeta", zeta)
        object.__setattr__(self, "rays_per_sensor", n)
        object.__setattr__(self, "sector_width", float(self.sector_width))
        object.__setattr__(self, "max_range", float(self.max_range))
        object.__setattr__(self, "noise_std", float(self.noise_std))
        object.__setattr__(self, "_offsets", offsets)
        object.__setattr__(self, "_ray_major", ray_major)

    @property
    def n_sensors(self) -> int:
        """Number of sensors."""
        return int(self.zeta.shape[0])

    def ray_offsets(self) -> FloatArray:
        """Ray angles relative to the heading (rad), (n_sensors, rays_per_sensor), read-only."""
        return self._offsets


def _group_min(best: FloatArray, rows: IntArray, vals: FloatArray) -> None:
    """In place: best[rows[p]] = min(best[rows[p]], vals[p]) for row-vectors vals (P, K)."""
    if rows.size == 0:
        return
    order = np.argsort(rows, kind="stable")
    rows = rows[order]
    vals = vals[order]
    starts = np.flatnonzero(np.r_[True, rows[1:] != rows[:-1]])
    red = np.minimum.reduceat(vals, starts, axis=0)
    u = rows[starts]
    best[u] = np.minimum(best[u], red)


def _cross_pairs(a: FloatArray, b: FloatArray, r: float) -> tuple[IntArray, IntArray]:
    """Index pairs (i, j) with |a_i - b_j| <= r, via k-d trees."""
    if a.shape[0] == 0 or b.shape[0] == 0:
        e = np.zeros(0, dtype=np.int64)
        return e, e
    m = cKDTree(a).sparse_distance_matrix(cKDTree(b), r, output_type="ndarray")
    return m["i"].astype(np.int64), m["j"].astype(np.int64)


def _check_bodies(
    poses: FloatArray, radii: FloatArray, active: NDArray[np.bool_] | None
) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
    p = np.asarray(poses, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"poses must be (N, 3) rows x, y, phi, got {p.shape}")
    n = p.shape[0]
    r = np.asarray(radii, dtype=np.float64)
    if r.shape != (n,):
        raise ValueError(f"radii must be ({n},), got {r.shape}")
    if (r < 0.0).any():
        raise ValueError("radii must be >= 0 m")
    if active is None:
        act = np.ones(n, dtype=bool)
    else:
        act = np.asarray(active, dtype=bool)
        if act.shape != (n,):
            raise ValueError(f"active must be ({n},) bool, got {act.shape}")
    return p, r, act


def read_ir(
    poses: FloatArray,
    radii: FloatArray,
    layout: SensorLayout,
    arena: Arena,
    rng: np.random.Generator | None = None,
    active: NDArray[np.bool_] | None = None,
    *,
    method: Literal["auto", "dense", "culled"] = "auto",
) -> FloatArray:
    """IR readings (m), (N, n_sensors), each in [0, max_range].

    ``poses`` (N, 3) x, y, phi; ``radii`` (N,) body radii (m). Robots with
    ``active`` False are not bodies (invisible to others) but their own
    sensors are still evaluated. Noise N(0, noise_std) is added and re-clipped
    only when ``rng`` is given and ``noise_std`` > 0. ``method`` picks the
    all-pairs ("dense") or k-d-tree culled ("culled") path; both give
    identical results, "auto" chooses by problem size.
    """
    p, rad, act = _check_bodies(poses, radii, active)
    if method not in ("auto", "dense", "culled"):
        raise ValueError(f"method must be 'auto', 'dense' or 'culled', got {method!r}")
    n = p.shape[0]
    n_s, n_r = layout.ray_offsets().shape
    k = n_s * n_r
    max_range = layout.max_range
    # Ray order within a robot is ray-major (k = r * n_s + s): cheap final min.
    # rays[0..3] = ox, oy, dx, dy (N, k): origins on the body surface, unit directions
    rays = np.empty((4, n, k))
    ox, oy, dx, dy = rays
    np.add(p[:, 2:3], layout._ray_major, out=ox)  # ray angles, overwritten below
    np.cos(ox, out=dx)
    np.sin(ox, out=dy)
    np.multiply(rad[:, None], rays[2:], out=rays[:2])
    rays[:2] += p[:, :2].T[:, :, None]  # = centre + R * direction
    n_circ = arena.circles.shape[0]
    n_seg = arena.segments.shape[0]
    small = False
    if method == "auto":
        dense_cost = n * k * (n_seg + n_circ + int(np.count_nonzero(act)))
        small = dense_cost <= DENSE_LIMIT
        method = "dense" if small else "culled"

    # Target-first layout (T, N, k): reducing over axis 0 is a fast element-wise min.
    if small:
        best = _small_best(p, rad, act, rays, max_range, arena)
    elif method == "dense":
        act_idx = np.flatnonzero(act)
        best = segment_distance(ox, oy, dx, dy, arena.segments[:, None, None, :]).min(axis=0)
        discs = np.column_stack([p[act_idx, :2], rad[act_idx]])
        targets = np.vstack([arena.circles, discs])
        if targets.shape[0]:
            t = circle_distance(ox, oy, dx, dy, targets[:, None, None, :])
            t[n_circ + np.arange(act_idx.shape[0]), act_idx, :] = np.inf
            best = np.minimum(best, t.min(axis=0))
        best = np.minimum(best, max_range)
    else:
        act_idx = np.flatnonzero(act)
        walls = arena.segments[:N_WALLS, None, None, :]
        best = np.minimum(segment_distance(ox, oy, dx, dy, walls).min(axis=0), max_range)
        reach = rad + max_range + _CULL_SLACK
        centres = p[:, :2]
        _polygon_pairs(best, centres, reach, ox, oy, dx, dy, arena)
        _disc_pairs(best, centres, rad, reach, act_idx, ox, oy, dx, dy, arena)

    out: FloatArray = best.reshape(n, n_r, n_s).min(axis=1)
    if rng is not None and layout.noise_std > 0.0:
        out = np.clip(out + rng.normal(0.0, layout.noise_std, out.shape), 0.0, max_range)
    return out


def _small_best(
    p: FloatArray, rad: FloatArray, act: NDArray[np.bool_], rays: FloatArray, max_range: float, arena: Arena
) -> FloatArray:
    """Nearest hit per ray (N, k), clipped to ``max_range``, for small teams.

    ``rays`` (4, N, k) holds ox, oy, dx, dy. One dense (N, targets) distance
    check lists the (robot, target) pairs in reach: walls (by their lines),
    polygon edges (by bounding circle), circle obstacles and other active
    robots' discs (by centre distance); the pair-wise kernels then run only
    on those pairs' rays. The checks are at least as inclusive as the culled
    path's, and a dropped pair can only give hits beyond ``max_range``, so
    readings are identical to the dense path's.
    """
    n = p.shape[0]
    x, y = p[:, 0], p[:, 1]
    reach = rad + max_range + _CULL_SLACK
    tab = arena.tables
    n_d = tab.circle_x.shape[0] + n  # disc targets: circle obstacles, then robots
    # (3, C + N + P) rows x, y, r: circle obstacles, robots, polygon bounding circles
    bodies = np.concatenate([p[:, :2].T, rad[None, :]])
    tgt = np.concatenate([tab.circle_cols, bodies, tab.bound_cols], axis=1)
    near = np.hypot(x[:, None] - tgt[0], y[:, None] - tgt[1]) <= reach[:, None] + tgt[2]
    robots = near[:, n_d - n : n_d]
    robots &= _others(n) & act  # only other, active robots are seen
    # (N, S): walls (a wall segment is no nearer than its line), then polygon edges
    seg = np.abs(p[:, _WALL_AXIS] - tab.wall_line) <= reach[:, None]
    if tab.edge_polygon.shape[0]:
        seg = np.concatenate([seg, near[:, n_d:][:, tab.edge_polygon]], axis=1)
    si, sj = np.nonzero(seg)
    ci, cj = np.nonzero(near[:, :n_d])
    n_s = si.shape[0]
    rows = np.concatenate([si, ci])
    best = np.full((n, rays.shape[2]), max_range)
    if rows.shape[0] == 0:
        return best
    ox, oy, dx, dy = rays[:, rows]
    vals: list[FloatArray] = []
    with np.errstate(divide="ignore", invalid="ignore"):
        if n_s:
            x0, y0, ex, ey = tab.segment_cols[:, sj, None]
            s = slice(None, n_s)
            vals.append(segment_distance_cols(ox[s], oy[s], dx[s], dy[s], x0, y0, ex, ey))
        if ci.shape[0]:
            cx, cy, r = tgt[:, cj, None]
            s = slice(n_s, None)
            vals.append(ray_circle_hits(ox[s], oy[s], dx[s], dy[s], cx, cy, r * r))
    np.minimum.at(best, rows, vals[0] if len(vals) == 1 else np.concatenate(vals))
    return best


@lru_cache(maxsize=64)
def _others(n: int) -> NDArray[np.bool_]:
    """(n, n) read-only mask, False on the diagonal."""
    m = ~np.eye(n, dtype=bool)
    m.setflags(write=False)
    return m


def _polygon_pairs(
    best: FloatArray,
    centres: FloatArray,
    reach: FloatArray,
    ox: FloatArray,
    oy: FloatArray,
    dx: FloatArray,
    dy: FloatArray,
    arena: Arena,
) -> None:
    """Culled rays vs polygon edges, for polygons whose bounding circle is in reach."""
    pb = arena.polygon_bounds
    if pb.shape[0] == 0:
        return
    i, kk = _cross_pairs(centres, pb[:, :2], float(reach.max() + pb[:, 2].max()))
    d = np.hypot(centres[i, 0] - pb[kk, 0], centres[i, 1] - pb[kk, 1])
    keep = d <= reach[i] + pb[kk, 2]
    i, kk = i[keep], kk[keep]
    grp, edge = concat_ranges(arena.polygon_edge_start[kk], arena.polygon_edge_count[kk])
    rows = i[grp]
    seg = arena.segments[edge][:, None, :]
    vals = segment_distance(ox[rows], oy[rows], dx[rows], dy[rows], seg)
    _group_min(best, rows, vals)


def _disc_pairs(
    best: FloatArray,
    centres: FloatArray,
    rad: FloatArray,
    reach: FloatArray,
    act_idx: IntArray,
    ox: FloatArray,
    oy: FloatArray,
    dx: FloatArray,
    dy: FloatArray,
    arena: Arena,
) -> None:
    """Culled rays vs circle obstacles and other active robots' discs."""
    circ = arena.circles
    rows_l: list[IntArray] = []
    tgt_l: list[FloatArray] = []
    if circ.shape[0]:
        i, j = _cross_pairs(centres, circ[:, :2], float(reach.max() + circ[:, 2].max()))
        d = np.hypot(centres[i, 0] - circ[j, 0], centres[i, 1] - circ[j, 1])
        keep = d <= reach[i] + circ[j, 2]
        rows_l.append(i[keep])
        tgt_l.append(circ[j[keep]])
    if act_idx.shape[0] and centres.shape[0] > 1:
        r_act = rad[act_idx]
        cut = float(reach.max() + r_act.max())
        pairs = cKDTree(centres).query_pairs(cut, output_type="ndarray").astype(np.int64)
        a = np.concatenate([pairs[:, 0], pairs[:, 1]])
        b = np.concatenate([pairs[:, 1], pairs[:, 0]])
        is_act = np.zeros(centres.shape[0], dtype=bool)
        is_act[act_idx] = True
        d = np.hypot(centres[a, 0] - centres[b, 0], centres[a, 1] - centres[b, 1])
        keep = is_act[b] & (d <= reach[a] + rad[b])
        a, b = a[keep], b[keep]
        rows_l.append(a)
        tgt_l.append(np.column_stack([centres[b], rad[b]]))
    if not rows_l:
        return
    rows = np.concatenate(rows_l)
    tgt = np.vstack(tgt_l)[:, None, :]
    vals = circle_distance(ox[rows], oy[rows], dx[rows], dy[rows], tgt)
    _group_min(best, rows, vals)
