"""Axis-aligned boxes against the obstacles of a world (corridor building, cube safety).

A box is a centre c (3,) and half extents h (3,) (a cube: h scalar), the closed set
|p - c| <= h per axis. Distances here are Euclidean distances between sets (0 when they touch).

- Columns and the ground / ceiling: exact. A column is disk x [0, height] and the box is
  rect x interval, so their distance is sqrt(d_xy^2 + d_z^2), d_xy the rect-disk distance and
  d_z the gap between the two intervals.
- Rings: the torus is the set of points within r of its tube-centre circle C, so
  dist(box, torus) = max(dist(box, C) - r, 0). dist(box, C) is the minimum over the circle angle
  of an R-Lipschitz function (R the major radius); it is bounded below by branch and bound on
  arcs (on an arc of width w with end values fa, fb the minimum is >= (fa + fb - R w) / 2),
  refined until the bound is within ``tol`` of the best sampled value. So ring results are
  rigorous lower bounds, within ``tol`` (default 1e-3 m) of the true distance.
"""

from __future__ import annotations

import numpy as np

from e2eplan.geometry.checks import GeometryError, as_nonnegative_finite, as_positive
from e2eplan.geometry.formulas import NUMPY_OPS, ring_local, torus_sd
from e2eplan.geometry.world import World, least_over_bounds_and_columns, ring_frames

BOX_TOL = 1e-3  # default ring tolerance (m)
_CHUNK = 4096  # boxes per chunk
_ARCS0 = 64  # initial arcs per circle
_MAX_DEPTH = 30
_MAX_ACTIVE = 1 << 21


def _as_boxes(center, half) -> tuple[np.ndarray, np.ndarray, tuple[int, ...]]:
    """center (..., 3), half (..., 3), (...) or scalar -> c (B, 3), h (B, 3), batch shape."""
    c = np.asarray(center, dtype=np.float64)
    if c.ndim == 0 or c.shape[-1] != 3:
        raise GeometryError(f"center: expected shape (..., 3), got {c.shape}")
    h = np.asarray(half, dtype=np.float64)
    if h.shape == c.shape:
        pass
    elif h.shape == c.shape[:-1] or h.ndim == 0:
        h = np.broadcast_to(h[..., None], c.shape)
    else:
        raise GeometryError(f"half: expected shape {c.shape}, {c.shape[:-1]} or scalar, "
                            f"got {h.shape}")
    if not (np.all(np.isfinite(c)) and np.all(np.isfinite(h))):
        raise GeometryError("center / half: contain NaN or infinite values")
    if np.any(h < 0):
        raise GeometryError("half: half extents must be >= 0")
    batch = c.shape[:-1]
    return c.reshape(-1, 3), np.ascontiguousarray(h.reshape(-1, 3)), batch


def point_box_distance(p: np.ndarray, center: np.ndarray, half: np.ndarray) -> np.ndarray:
    """Euclidean distance from points to boxes (0 inside); all (..., 3), broadcast -> (...)."""
    e = np.maximum(np.abs(p - center) - half, 0.0)
    return np.sqrt(np.einsum("...i,...i->...", e, e))


def box_distance_columns(columns: np.ndarray, center: np.ndarray, half: np.ndarray
                         ) -> np.ndarray:
    """Exact distance between each box and each column: columns (n, 4), center / half (B, 3)
    -> (B, n), 0 where they touch."""
    cols = np.asarray(columns, dtype=np.float64).reshape(-1, 4)
    c, h = center[:, None, :], half[:, None, :]
    ex = np.maximum(np.abs(cols[:, 0] - c[..., 0]) - h[..., 0], 0.0)
    ey = np.maximum(np.abs(cols[:, 1] - c[..., 1]) - h[..., 1], 0.0)
    d_xy = np.maximum(np.hypot(ex, ey) - cols[:, 2], 0.0)
    d_z = np.maximum(np.maximum(-(c[..., 2] + h[..., 2]), (c[..., 2] - h[..., 2]) - cols[:, 3]),
                     0.0)
    return np.hypot(d_xy, d_z)


def box_distance_bounds(ceiling: float, center: np.ndarray, half: np.ndarray) -> np.ndarray:
    """Exact distance of each box (B, 3) to the ground z <= 0 and the ceiling z >= ceiling
    (their minimum) -> (B,)."""
    lo = center[:, 2] - half[:, 2]
    hi = center[:, 2] + half[:, 2]
    return np.maximum(np.minimum(lo, float(ceiling) - hi), 0.0)


def _circle_centre_distance(rings: np.ndarray, center: np.ndarray) -> np.ndarray:
    """Distance from box centres (B, 3) to each ring's tube-centre circle -> (B, m)."""
    p = center[:, None, :]
    a, u, v = ring_local(p[..., 0] - rings[:, 0], p[..., 1] - rings[:, 1],
                         p[..., 2] - rings[:, 2], np.cos(rings[:, 3]), np.sin(rings[:, 3]))
    return torus_sd(a, u, v, rings[:, 4], 0.0, NUMPY_OPS)


def box_circle_lower_bound(center, half, c_centre, e1, e2, radius, cap, tol: float = BOX_TOL,
                           stop_below=None) -> np.ndarray:
    """Lower bound of the distance from boxes to circles, pairwise (K pairs).

    center, half (K, 3): boxes; c_centre (K, 3), e1, e2 (K, 3) orthonormal in-plane basis,
    radius (K,): circles c(t) = c_centre + radius (cos t e1 + sin t e2). cap (K,): refinement
    stops for a pair once its bound exceeds cap (the value then only says "> cap");
    stop_below (K,) optional: stop as soon as a sampled distance is <= stop_below.
    Returns lb (K,) with lb <= true distance, and true - lb <= tol whenever lb <= cap.
    """
    k = center.shape[0]
    if k == 0:
        return np.zeros(0)
    stop = np.full(k, -np.inf) if stop_below is None else np.asarray(stop_below, dtype=float)

    def dist(pair: np.ndarray, t: np.ndarray) -> np.ndarray:
        pts = (c_centre[pair] + radius[pair, None]
               * (np.cos(t)[:, None] * e1[pair] + np.sin(t)[:, None] * e2[pair]))
        return point_box_distance(pts, center[pair], half[pair])

    width = 2.0 * np.pi / _ARCS0
    pair = np.repeat(np.arange(k), _ARCS0)
    ta = np.tile(np.arange(_ARCS0) * width, k)
    f = dist(pair, ta).reshape(k, _ARCS0)
    ub = f.min(axis=1)
    fa = f.reshape(-1)
    fb = np.roll(f, -1, axis=1).reshape(-1)
    lb_floor = np.full(k, np.inf)
    for depth in range(_MAX_DEPTH + 1):
        lbi = np.maximum(0.5 * (fa + fb - radius[pair] * width), 0.0)
        done = (lbi >= ub[pair] - tol) | (lbi > cap[pair]) | (ub[pair] <= stop[pair])
        last = depth == _MAX_DEPTH or 2 * int(np.count_nonzero(~done)) > _MAX_ACTIVE
        if last:
            done[:] = True
        np.minimum.at(lb_floor, pair[done], lbi[done])
        keep = ~done
        if not np.any(keep):
            break
        pair, ta, fa, fb = pair[keep], ta[keep], fa[keep], fb[keep]
        width *= 0.5
        tm = ta + width
        fm = dist(pair, tm)
        np.minimum.at(ub, pair, fm)
        pair = np.concatenate([pair, pair])
        ta = np.concatenate([ta, tm])
        fa, fb = np.concatenate([fa, fm]), np.concatenate([fm, fb])
    return np.minimum(lb_floor, ub)


def _ring_pairs_lower_bound(world: World, c: np.ndarray, h: np.ndarray, bi: np.ndarray,
                            ri: np.ndarray, cap_circle: np.ndarray, tol: float,
                            stop_below=None) -> np.ndarray:
    """Box bi[j] vs ring ri[j]: lower bound of the box-torus distance (K,)."""
    rings = world.rings[ri]
    centre, _, basis = ring_frames(rings)
    lb = box_circle_lower_bound(c[bi], h[bi], centre, basis[:, 0], basis[:, 1], rings[:, 4],
                                cap_circle, tol, stop_below)
    return np.maximum(lb - rings[:, 5], 0.0)


def boxes_intersect(world: World, center: np.ndarray, half: np.ndarray, inflate: float = 0.0,
                    *, bounds: bool = True, tol: float = BOX_TOL) -> np.ndarray:
    """Whether each box touches an obstacle inflated by ``inflate`` (distance <= inflate).

    center (..., 3); half (..., 3), (...) for cubes, or a scalar -> (...) bool. ``bounds``
    counts the ground z = 0 and the ceiling z = size[2]. Exact for columns and the bounds;
    conservative for rings: a box within ``inflate`` of a ring is always flagged, and a flagged
    box is within ``inflate + tol`` of it (tol default 1e-3 m).
    """
    c, h, batch = _as_boxes(center, half)
    inflate = as_nonnegative_finite(inflate, "inflate")
    tol = as_positive(tol, "tol")
    out = np.zeros(c.shape[0], dtype=bool)
    rings = world.rings
    for s in range(0, c.shape[0], _CHUNK):
        cc, hh = c[s:s + _CHUNK], h[s:s + _CHUNK]
        hit = np.zeros(cc.shape[0], dtype=bool)
        if bounds:
            hit |= box_distance_bounds(world.ceiling, cc, hh) <= inflate
        if world.columns.shape[0]:
            hit |= np.any(box_distance_columns(world.columns, cc, hh) <= inflate, axis=1)
        if rings.shape[0]:
            thr = inflate + rings[:, 5]  # (m,) on the circle distance
            dc = _circle_centre_distance(rings, cc)  # (b, m)
            hit |= np.any(dc <= thr, axis=1)  # the centre itself is near the ring
            maybe = (dc - np.linalg.norm(hh, axis=1)[:, None] <= thr) & ~hit[:, None]
            bi, ri = np.nonzero(maybe)
            if bi.size:
                lb = _ring_pairs_lower_bound(world, cc, hh, bi, ri, thr[ri], tol,
                                             stop_below=thr[ri])
                np.logical_or.at(hit, bi, lb <= inflate)
        out[s:s + _CHUNK] = hit
    return out.reshape(batch)


def box_clearance(world: World, center: np.ndarray, half: np.ndarray, *, bounds: bool = True,
                  tol: float = BOX_TOL) -> np.ndarray:
    """Lower bound of the distance from each box to the nearest obstacle: (...) >= 0, 0 when
    the box touches one, +inf with no obstacle. Exact for columns and the bounds; for rings
    within ``tol`` below the true distance. Consistent with :func:`boxes_intersect`:
    ``box_clearance <= inflate`` whenever ``boxes_intersect(..., inflate)`` holds exactly."""
    c, h, batch = _as_boxes(center, half)
    tol = as_positive(tol, "tol")
    out = np.full(c.shape[0], np.inf)
    rings = world.rings
    for s in range(0, c.shape[0], _CHUNK):
        cc, hh = c[s:s + _CHUNK], h[s:s + _CHUNK]
        best = least_over_bounds_and_columns(world, bounds, box_distance_bounds, box_distance_columns, cc, hh)
        if rings.shape[0]:
            dc = _circle_centre_distance(rings, cc)  # (b, m)
            upper = np.minimum(best, np.maximum(dc - rings[:, 5], 0.0).min(axis=1))
            lower_c = dc - np.linalg.norm(hh, axis=1)[:, None]  # circle-distance lower bound
            maybe = lower_c - rings[:, 5] < upper[:, None]
            bi, ri = np.nonzero(maybe)
            if bi.size:
                lb = _ring_pairs_lower_bound(world, cc, hh, bi, ri,
                                             upper[bi] + rings[ri, 5], tol)
                np.minimum.at(best, bi, lb)
        out[s:s + _CHUNK] = best
    return out.reshape(batch)
