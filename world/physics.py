"""Unicycle kinematics and positional collision resolution for disc robots.

Lengths in m, time in s, angles in rad wrapped to (-pi, pi].
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Literal, NamedTuple

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from protocol.geometry import concat_ranges, wrap_angles
from world.arena import Arena

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

#: ``Contact.b`` codes: robot index >= 0, WALL, CIRCLE_BASE - k, POLYGON_BASE - k.
WALL = -1
CIRCLE_BASE = -2
POLYGON_BASE = -1000
#: Gap (m) within which bodies count as touching.
CONTACT_TOL = 1e-6
#: Bodies are pushed this far (m) beyond exact touching, so rounding never overlaps.
_SKIN = 1e-12
_TINY = 1e-12
#: ``method="auto"`` first tries the no-contact shortcut (``_clear``) up to this many active robots.
SMALL_TEAM = 48
#: Extra slack (m) on the polygon bounding-circle test of ``_clear``; pairs
#: within it get the exact polygon geometry, so it only needs to exceed rounding.
_BOUND_SLACK = 1e-6


def step_unicycle(poses: FloatArray, v: FloatArray, omega: FloatArray, dt: float) -> FloatArray:
    """Forward-Euler unicycle step: poses (N, 3) x, y, phi; v (N,) m/s; omega (N,) rad/s; dt s."""
    p = np.asarray(poses, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"poses must be (N, 3), got {p.shape}")
    v_ = np.broadcast_to(np.asarray(v, dtype=np.float64), (p.shape[0],))
    w_ = np.broadcast_to(np.asarray(omega, dtype=np.float64), (p.shape[0],))
    if not dt >= 0.0:
        raise ValueError(f"dt must be >= 0 s, got {dt}")
    out = np.empty_like(p)
    out[:, 0] = p[:, 0] + v_ * np.cos(p[:, 2]) * dt
    out[:, 1] = p[:, 1] + v_ * np.sin(p[:, 2]) * dt
    out[:, 2] = wrap_angles(p[:, 2] + w_ * dt)
    return out


@dataclass(frozen=True)
class Contact:
    """One touching pair: robot ``a`` and body ``b`` at contact point (x, y) in m.

    ``b`` >= 0: another robot (then a < b); ``WALL`` (-1): a wall (one contact
    per wall side touched); ``CIRCLE_BASE - k`` (-2 - k): circle obstacle k;
    ``POLYGON_BASE - k`` (-1000 - k): polygon k. See ``kind`` / ``index``.
    """

    a: int
    b: int
    x: float
    y: float

    @property
    def kind(self) -> Literal["robot", "wall", "circle", "polygon"]:
        """What ``b`` is."""
        if self.b >= 0:
            return "robot"
        if self.b == WALL:
            return "wall"
        return "circle" if self.b > POLYGON_BASE else "polygon"

    @property
    def index(self) -> int:
        """Robot, circle or polygon index of ``b`` (-1 for a wall)."""
        kind = self.kind
        if kind == "robot":
            return self.b
        if kind == "circle":
            return CIRCLE_BASE - self.b
        if kind == "polygon":
            return POLYGON_BASE - self.b
        return -1


class _Cand(NamedTuple):
    """Candidate pairs, each sorted lexicographically (identical in both paths)."""

    rr_a: IntArray
    rr_b: IntArray
    c_i: IntArray
    c_j: IntArray
    p_i: IntArray
    p_k: IntArray


class _PolyGeom(NamedTuple):
    cx: FloatArray  # closest boundary point per (robot, polygon) pair
    cy: FloatArray
    dist: FloatArray  # distance centre -> boundary
    inside: BoolArray
    nx: FloatArray  # outward normal of the closest edge
    ny: FloatArray


def _lex(a: IntArray, b: IntArray) -> tuple[IntArray, IntArray]:
    o = np.lexsort((b, a))
    return a[o].astype(np.int64), b[o].astype(np.int64)


def _cross(a: FloatArray, b: FloatArray, r: float) -> tuple[IntArray, IntArray]:
    if a.shape[0] == 0 or b.shape[0] == 0:
        e = np.zeros(0, dtype=np.int64)
        return e, e
    m = cKDTree(a).sparse_distance_matrix(cKDTree(b), r, output_type="ndarray")
    return _lex(m["i"], m["j"])


def _candidates(q: FloatArray, r: FloatArray, arena: Arena, dense: bool, margin: float) -> _Cand:
    n = q.shape[0]
    n_c, n_p = arena.circles.shape[0], arena.polygon_bounds.shape[0]
    if dense:
        return _dense_candidates(n, n_c, n_p)
    rmax = float(r.max())
    pairs = cKDTree(q).query_pairs(2.0 * rmax + margin, output_type="ndarray")
    a, b = _lex(pairs[:, 0], pairs[:, 1])
    ci, cj = _cross(q, arena.circles[:, :2], rmax + arena.max_circle_radius + margin)
    pr = float(arena.polygon_bounds[:, 2].max()) if n_p else 0.0
    pi, pk = _cross(q, arena.polygon_bounds[:, :2], rmax + pr + margin)
    return _Cand(a, b, ci, cj, pi, pk)


@lru_cache(maxsize=64)
def _dense_candidates(n: int, n_c: int, n_p: int) -> _Cand:
    """All pairs for n robots, n_c circles, n_p polygons (read-only, cached by size)."""
    a, b = np.triu_indices(n, 1)
    ci, cj = np.repeat(np.arange(n), n_c), np.tile(np.arange(n_c), n)
    pi, pk = np.repeat(np.arange(n), n_p), np.tile(np.arange(n_p), n)
    cols = [x.astype(np.int64) for x in (a, b, ci, cj, pi, pk)]
    for x in cols:
        x.setflags(write=False)
    return _Cand(*cols)


def _polygon_geometry(q: FloatArray, pi: IntArray, pk: IntArray, arena: Arena) -> _PolyGeom:
    """Closest boundary point, distance, inside flag and edge normal per (robot, polygon)."""
    counts = arena.polygon_edge_count[pk]
    grp, edge = concat_ranges(arena.polygon_edge_start[pk], counts)
    starts = np.cumsum(counts) - counts
    px, py = q[pi[grp], 0], q[pi[grp], 1]
    s = arena.segments[edge]
    x0, y0 = s[:, 0], s[:, 1]
    ex, ey = s[:, 2] - x0, s[:, 3] - y0
    l2 = ex * ex + ey * ey
    t = np.clip(((px - x0) * ex + (py - y0) * ey) / l2, 0.0, 1.0)
    cx, cy = x0 + t * ex, y0 + t * ey
    d2 = (px - cx) ** 2 + (py - cy) ** 2
    straddle = (y0 > py) != (s[:, 3] > py)
    with np.errstate(divide="ignore", invalid="ignore"):
        xint = x0 + (py - y0) * ex / ey
    crosses = straddle & (px < xint)
    inside = (np.add.reduceat(crosses.astype(np.int64), starts) % 2) == 1
    dmin = np.minimum.reduceat(d2, starts)
    pos = np.flatnonzero(d2 == dmin[grp])
    first = pos[np.r_[True, grp[pos][1:] != grp[pos][:-1]]]
    ln = np.sqrt(l2[first])
    return _PolyGeom(cx[first], cy[first], np.sqrt(dmin), inside, ey[first] / ln, -ex[first] / ln)


def _accumulate(q: FloatArray, rows: IntArray, dx: FloatArray, dy: FloatArray) -> None:
    """In place: q[rows] += (dx, dy), summing repeated rows (Jacobi update)."""
    n = q.shape[0]
    q[:, 0] += np.bincount(rows, weights=dx, minlength=n)
    q[:, 1] += np.bincount(rows, weights=dy, minlength=n)


def _push_pairs(q: FloatArray, r: FloatArray, a: IntArray, b: IntArray, pinned: BoolArray) -> tuple[IntArray, IntArray]:
    """One Jacobi pass over robot-robot overlaps; returns the overlapping pairs.

    Each overlap is split half/half, except that a robot ``pinned`` against a
    static (pushed by one in the last pass) takes only a quarter and its
    partner three quarters, which speeds up robots stacked against statics.
    """
    dx = q[b, 0] - q[a, 0]
    dy = q[b, 1] - q[a, 1]
    d = np.hypot(dx, dy)
    ov = r[a] + r[b] - d
    m = ov > 0.0
    if not np.any(m):
        e = np.zeros(0, dtype=np.int64)
        return e, e
    a, b, dx, dy, d, ov = a[m], b[m], dx[m], dy[m], d[m], ov[m]
    ok = d > _TINY
    nx = np.where(ok, dx / np.where(ok, d, 1.0), 1.0)
    ny = np.where(ok, dy / np.where(ok, d, 1.0), 0.0)
    pa, pb = pinned[a], pinned[b]
    share_a = np.where(pa == pb, 0.5, np.where(pa, 0.25, 0.75))
    ha = share_a * (ov + _SKIN)
    hb = (ov + _SKIN) - ha
    ab = np.concatenate([a, b])
    _accumulate(q, ab, np.concatenate([-ha * nx, hb * nx]), np.concatenate([-ha * ny, hb * ny]))
    return a, b


def _push_statics(q: FloatArray, r: FloatArray, arena: Arena, cand: _Cand) -> BoolArray:
    """Push robots out of circles, polygons, then walls (Jacobi per kind); (N,) moved mask."""
    moved = np.zeros(q.shape[0], dtype=bool)
    circ = arena.circles
    ci, cj = cand.c_i, cand.c_j
    dx = q[ci, 0] - circ[cj, 0]
    dy = q[ci, 1] - circ[cj, 1]
    d = np.hypot(dx, dy)
    m = d < r[ci] + circ[cj, 2]
    ci, cj, dx, dy, d = ci[m], cj[m], dx[m], dy[m], d[m]
    if ci.size:
        moved[ci] = True
        ok = d > _TINY
        nx = np.where(ok, dx / np.where(ok, d, 1.0), 1.0)
        ny = np.where(ok, dy / np.where(ok, d, 1.0), 0.0)
        push = r[ci] + circ[cj, 2] + _SKIN - d
        _accumulate(q, ci, push * nx, push * ny)
    pi, pk = cand.p_i, cand.p_k
    if pi.size:
        g = _polygon_geometry(q, pi, pk, arena)
        m = g.inside | (g.dist < r[pi])
        pi, pk = pi[m], pk[m]
        if pi.size:
            moved[pi] = True
            cx, cy, dist, ins = g.cx[m], g.cy[m], g.dist[m], g.inside[m]
            ox, oy = q[pi, 0] - cx, q[pi, 1] - cy  # boundary -> centre
            ok = dist > _TINY
            sgn = np.where(ins, -1.0, 1.0) / np.where(ok, dist, 1.0)
            nx = np.where(ok, ox * sgn, g.nx[m])
            ny = np.where(ok, oy * sgn, g.ny[m])
            tx = cx + nx * (r[pi] + _SKIN) - q[pi, 0]
            ty = cy + ny * (r[pi] + _SKIN) - q[pi, 1]
            _accumulate(q, pi, tx, ty)
    xmin, ymin, xmax, ymax = arena.bounds
    for col, lo, hi in ((0, xmin, xmax), (1, ymin, ymax)):
        clipped = np.clip(q[:, col], lo + r + _SKIN, hi - r - _SKIN)
        moved |= clipped != q[:, col]
        q[:, col] = clipped
    return moved


def resolve_collisions(
    poses: FloatArray,
    radii: FloatArray,
    arena: Arena,
    active: BoolArray | None = None,
    *,
    iterations: int = 100,
    method: Literal["auto", "dense", "culled"] = "auto",
) -> tuple[FloatArray, list[Contact]]:
    """Push overlapping bodies apart; returns (poses (N, 3), contacts).

    Each pass splits robot-robot overlaps along the centre line (Jacobi,
    half each; 1/4 : 3/4 when one is pressed against a static), then pushes
    robots out of circles, polygons (through the nearest edge, also when a
    centre ended inside) and walls (clamped inside the bounds). Passes repeat up to ``iterations`` times until nothing
    overlaps, so statics end non-overlapping and robot-robot overlap is
    < 1e-9 m except in jammed configurations. Headings are unchanged;
    inactive robots are not bodies and are returned unchanged.

    Contacts: every pair overlapping in the input ``poses`` or touching
    within ``CONTACT_TOL`` at the end, once each, sorted by (a, b code); the
    point is on the touched body's surface (robot pairs: mid-gap point).
    ``method`` selects all-pairs ("dense") or k-d-tree ("culled") candidates;
    both give the same result. "auto" picks one by size and, for small teams,
    first returns early when nothing is within ``CONTACT_TOL`` of touching
    (same result, far cheaper).
    """
    p = np.array(poses, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"poses must be (N, 3), got {p.shape}")
    n_all = p.shape[0]
    rad = np.asarray(radii, dtype=np.float64)
    if rad.shape != (n_all,) or np.any(rad <= 0.0):
        raise ValueError(f"radii must be ({n_all},) and > 0 m")
    act = np.ones(n_all, dtype=bool) if active is None else np.asarray(active, dtype=bool)
    if act.shape != (n_all,):
        raise ValueError(f"active must be ({n_all},) bool, got {act.shape}")
    if method not in ("auto", "dense", "culled"):
        raise ValueError(f"method must be 'auto', 'dense' or 'culled', got {method!r}")
    if iterations < 1:
        raise ValueError(f"iterations must be >= 1, got {iterations}")
    if arena.circles.shape[0] > CIRCLE_BASE - POLYGON_BASE:
        raise ValueError("Contact encoding supports at most 998 circle obstacles")
    xmin, ymin, xmax, ymax = arena.bounds
    idx = np.flatnonzero(act)
    if idx.size == 0:
        return p, []
    r = rad[idx]
    if 2.0 * float(r.max()) >= min(xmax - xmin, ymax - ymin):
        raise ValueError("a robot is too large to fit between the walls")
    q = p[idx, :2].copy()
    n = q.shape[0]
    if method == "auto" and n <= SMALL_TEAM and _clear(q, r, arena):
        return p, []  # nothing overlaps or touches: the general path would not move anything
    if method == "auto":
        n_t = arena.circles.shape[0] + arena.polygon_bounds.shape[0]
        method = "dense" if n <= 48 and n * (n + n_t) <= 20_000 else "culled"
    dense = method == "dense"
    margin = max(0.5 * float(r.max()), 0.01)
    cand = _candidates(q, r, arena, dense, margin)
    q_ref = q.copy()
    touched_in = _touching(q, r, arena, cand, 0.0)
    pinned = np.zeros(n, dtype=bool)
    for _ in range(iterations):
        a, _b = _push_pairs(q, r, cand.rr_a, cand.rr_b, pinned)
        pinned = _push_statics(q, r, arena, cand)
        if a.size == 0 and not pinned.any():
            break
        if not dense and float(np.max(np.abs(q - q_ref))) > 0.25 * margin:
            cand = _candidates(q, r, arena, dense, margin)
            q_ref = q.copy()
    # Pass over statics once more so robots end exactly clear of them.
    for _ in range(4):
        if not _push_statics(q, r, arena, cand).any():
            break
    p[idx, :2] = q
    touched = [_union(x, y) for x, y in zip(touched_in, _touching(q, r, arena, cand, CONTACT_TOL), strict=True)]
    contacts = _contacts(q, r, arena, touched[0], touched[1], touched[2])
    return p, [Contact(int(idx[a]), int(idx[b]) if b >= 0 else b, x, y) for a, b, x, y in contacts]


def _clear(q: FloatArray, r: FloatArray, arena: Arena) -> bool:
    """True if no body is within ``CONTACT_TOL`` of touching and no wall clamp applies.

    Then ``resolve_collisions`` would neither move anything nor report a
    contact. Every test is a strict "all clear" comparison on the same
    expressions as ``_touching`` / ``_contacts`` / ``_push_statics``, so NaN
    or borderline cases fall through to the general path (False).
    """
    x, y = q[:, 0], q[:, 1]
    if x.shape[0] > 1:
        d = np.hypot(x[None, :] - x[:, None], y[None, :] - y[:, None])
        np.fill_diagonal(d, np.inf)
        if not (d > r[:, None] + r[None, :] + CONTACT_TOL).all():
            return False
    xmin, ymin, xmax, ymax = arena.bounds
    # walls: clamp is a no-op and every gap is beyond contact tolerance
    gap = r + CONTACT_TOL
    for c, lo, hi in ((x, xmin, xmax), (y, ymin, ymax)):
        if not ((c >= lo + r + _SKIN).all() and (c <= hi - r - _SKIN).all()):
            return False
        if not ((c - lo > gap).all() and (hi - c > gap).all()):
            return False
    tab = arena.tables
    if tab.circle_x.shape[0]:
        d = np.hypot(x[:, None] - tab.circle_x, y[:, None] - tab.circle_y)
        if not (d > r[:, None] + tab.circle_r + CONTACT_TOL).all():
            return False
    if tab.bound_x.shape[0]:
        d = np.hypot(x[:, None] - tab.bound_x, y[:, None] - tab.bound_y)
        near = ~(d > r[:, None] + tab.bound_r + (CONTACT_TOL + _BOUND_SLACK))
        if near.any():
            pi, pk = np.nonzero(near)
            pi, pk = pi.astype(np.int64), pk.astype(np.int64)
            g = _polygon_geometry(q, pi, pk, arena)
            if not ((~g.inside) & (g.dist > r[pi] + CONTACT_TOL)).all():
                return False
    return True


Pairs = tuple[IntArray, IntArray]


def _touching(q: FloatArray, r: FloatArray, arena: Arena, cand: _Cand, tol: float) -> tuple[Pairs, Pairs, Pairs]:
    """Candidate pairs within ``tol`` (m) of touching: (robot-robot, robot-circle, robot-polygon)."""
    a, b = cand.rr_a, cand.rr_b
    rr = np.hypot(q[b, 0] - q[a, 0], q[b, 1] - q[a, 1]) <= r[a] + r[b] + tol
    circ = arena.circles
    ci, cj = cand.c_i, cand.c_j
    cc = np.hypot(q[ci, 0] - circ[cj, 0], q[ci, 1] - circ[cj, 1]) <= r[ci] + circ[cj, 2] + tol
    pi, pk = cand.p_i, cand.p_k
    if pi.size:
        g = _polygon_geometry(q, pi, pk, arena)
        pp = g.inside | (g.dist <= r[pi] + tol)
        pi, pk = pi[pp], pk[pp]
    return (a[rr], b[rr]), (ci[cc], cj[cc]), (pi, pk)


def _union(x: Pairs, y: Pairs) -> Pairs:
    """Union of two pair sets, sorted lexicographically, without duplicates."""
    a = np.concatenate([x[0], y[0]])
    b = np.concatenate([x[1], y[1]])
    if a.size == 0:
        return a.astype(np.int64), b.astype(np.int64)
    # indices are >= 0 and < 2**31: one int64 key sorts exactly like (a, b)
    key = np.unique((a.astype(np.int64) << 32) | b.astype(np.int64))
    return key >> 32, key & 0xFFFFFFFF


def _contacts(
    q: FloatArray, r: FloatArray, arena: Arena, rr: Pairs, cc: Pairs, pp: Pairs
) -> list[tuple[int, int, float, float]]:
    """Contacts (local robot indices) as (a, b code, x, y) at the final positions, sorted."""
    out: dict[str, list[NDArray[np.generic]]] = {"a": [], "b": [], "x": [], "y": []}
    a, b = rr
    dx, dy = q[b, 0] - q[a, 0], q[b, 1] - q[a, 1]
    d = np.hypot(dx, dy)
    ok = d > _TINY
    s = np.where(ok, (r[a] + 0.5 * (d - r[a] - r[b])) / np.where(ok, d, 1.0), 0.0)
    _put(out, a, b, q[a, 0] + s * dx, q[a, 1] + s * dy)
    circ = arena.circles
    ci, cj = cc
    dx, dy = q[ci, 0] - circ[cj, 0], q[ci, 1] - circ[cj, 1]
    d = np.hypot(dx, dy)
    s = circ[cj, 2] / np.where(d > _TINY, d, 1.0)
    _put(out, ci, CIRCLE_BASE - cj, circ[cj, 0] + s * dx, circ[cj, 1] + s * dy)
    pi, pk = pp
    if pi.size:
        g = _polygon_geometry(q, pi, pk, arena)
        _put(out, pi, POLYGON_BASE - pk, g.cx, g.cy)
    xmin, ymin, xmax, ymax = arena.bounds
    gaps = (q[:, 0] - xmin, q[:, 1] - ymin, xmax - q[:, 0], ymax - q[:, 1])
    for side, gap in enumerate(gaps):
        w = np.flatnonzero(gap <= r + CONTACT_TOL).astype(np.int64)
        wx = np.full(w.shape, (xmin, 0.0, xmax, 0.0)[side]) if side % 2 == 0 else q[w, 0]
        wy = q[w, 1] if side % 2 == 0 else np.full(w.shape, (0.0, ymin, 0.0, ymax)[side])
        _put(out, w, np.full(w.shape, WALL, dtype=np.int64), wx, wy)
    ca, cb = (np.concatenate(out[k]).astype(np.int64) for k in ("a", "b"))
    cx, cy = (np.concatenate(out[k]).astype(np.float64) for k in ("x", "y"))
    # per robot a: robots (b ascending), then walls, circles, polygons
    order = np.lexsort((cy, cx, np.where(cb >= 0, cb, np.iinfo(np.int64).max // 2 - cb), ca))
    return [(int(ca[i]), int(cb[i]), float(cx[i]), float(cy[i])) for i in order]


def _put(
    out: dict[str, list[NDArray[np.generic]]],
    a: IntArray,
    b: IntArray,
    x: FloatArray,
    y: FloatArray,
) -> None:
    for key, val in (("a", a), ("b", b), ("x", x), ("y", y)):
        out[key].append(val)
