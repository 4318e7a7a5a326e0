"""Ray casts against the obstacles of a world (depth rendering tests, classical map builder).

Rays start at ``origins`` and run along ``dirs`` (normalised here). The result is the distance
along the ray to the first obstacle surface, ``max_dist`` when nothing is hit before it
(pass ``np.inf`` to get inf), and 0 for a ray that starts inside an obstacle.

- ground / ceiling planes and columns (capped cylinders, caps included): exact, analytic
  (the ray's parameter interval inside the infinite cylinder intersected with the one inside
  the slab 0 <= z <= height).
- rings: sphere tracing on the exact torus SDF, started where the ray enters the ring's bounding
  sphere and axial slab. The steps never pass through the surface, so the returned distance is
  never beyond the true hit; a hit is declared where the torus distance falls below ``tol``
  (default 1e-5 m), so the hit point lies within ``tol`` of the surface (a ray grazing within
  ``tol`` counts as a hit). After ``max_steps`` steps without a decision, the current distance
  is returned as a hit (a safe, early answer; not seen in practice).
"""

from __future__ import annotations

import numpy as np

from e2eplan.geometry.checks import GeometryError, as_points, as_positive
from e2eplan.geometry.formulas import NUMPY_OPS, ring_local, torus_sd
from e2eplan.geometry.world import World, least_over_bounds_and_columns

RAY_TOL = 1e-5
_CHUNK = 8192
_MAX_STEPS = 400
_EPS_PAR = 1e-12


def _slab(o: np.ndarray, d: np.ndarray, lo, hi) -> tuple[np.ndarray, np.ndarray]:
    """Parameter interval of o + t d inside lo <= x <= hi (elementwise, broadcast);
    empty intervals come out as t0 > t1."""
    par = np.abs(d) < _EPS_PAR
    safe = np.where(par, 1.0, d)
    ta, tb = (lo - o) / safe, (hi - o) / safe
    t0, t1 = np.minimum(ta, tb), np.maximum(ta, tb)
    inside = (o >= lo) & (o <= hi)
    t0 = np.where(par, np.where(inside, -np.inf, np.inf), t0)
    t1 = np.where(par, np.where(inside, np.inf, -np.inf), t1)
    return t0, t1


def _quadratic_interval(b_half, a, c) -> tuple[np.ndarray, np.ndarray]:
    """Interval of t where a t^2 + 2 b_half t + c <= 0 (a >= 0), stable roots;
    empty as t0 > t1. With a ~ 0 it is all t when c <= 0, else empty."""
    disc = b_half * b_half - a * c
    ok = disc >= 0.0
    sq = np.sqrt(np.where(ok, disc, 0.0))
    q = -(b_half + np.where(b_half >= 0.0, sq, -sq))
    flat = a < _EPS_PAR
    safe_a = np.where(flat, 1.0, a)
    safe_q = np.where(q == 0.0, 1.0, q)
    r1 = q / safe_a
    r2 = np.where(q == 0.0, r1, c / safe_q)
    t0, t1 = np.minimum(r1, r2), np.maximum(r1, r2)
    t0 = np.where(ok, t0, np.inf)
    t1 = np.where(ok, t1, -np.inf)
    t0 = np.where(flat, np.where(c <= 0.0, -np.inf, np.inf), t0)
    t1 = np.where(flat, np.where(c <= 0.0, np.inf, -np.inf), t1)
    return t0, t1


def ray_cast_columns(columns: np.ndarray, o: np.ndarray, d: np.ndarray) -> np.ndarray:
    """First-hit distance of unit rays o, d (R, 3) on each column -> (R, n); inf when missed,
    0 when the origin is inside."""
    cols = np.asarray(columns, dtype=np.float64).reshape(-1, 4)
    ox = o[:, None, 0] - cols[:, 0]
    oy = o[:, None, 1] - cols[:, 1]
    dx, dy = d[:, None, 0], d[:, None, 1]
    a = dx * dx + dy * dy
    b = ox * dx + oy * dy
    c = ox * ox + oy * oy - cols[:, 2] ** 2
    t0, t1 = _quadratic_interval(b, np.broadcast_to(a, b.shape), c)
    z0, z1 = _slab(o[:, None, 2], d[:, None, 2], 0.0, cols[:, 3])
    enter, leave = np.maximum(t0, z0), np.minimum(t1, z1)
    hit = (enter <= leave) & (leave >= 0.0)
    return np.where(hit, np.maximum(enter, 0.0), np.inf)


def ray_cast_bounds(ceiling: float, o: np.ndarray, d: np.ndarray) -> np.ndarray:
    """First-hit distance of unit rays (R, 3) on the ground z <= 0 or the ceiling z >= ceiling
    -> (R,); inf when missed, 0 when the origin is outside 0 < z < ceiling."""
    t0, t1 = _slab(o[:, 2], d[:, 2], 0.0, float(ceiling))
    inside = (o[:, 2] > 0.0) & (o[:, 2] < ceiling)
    return np.where(inside, np.where(t1 >= 0.0, t1, np.inf), 0.0)


def ray_cast_rings(rings: np.ndarray, o: np.ndarray, d: np.ndarray, t_max: np.ndarray,
                   tol: float = RAY_TOL) -> np.ndarray:
    """First-hit distance of unit rays (R, 3) on the union of the rings, searched up to
    t_max (R,) -> (R,); inf when nothing is hit before t_max. Sphere tracing (module doc)."""
    rg = np.asarray(rings, dtype=np.float64).reshape(-1, 6)
    out = np.full(o.shape[0], np.inf)
    if rg.shape[0] == 0:
        return out
    cos_y, sin_y = np.cos(rg[:, 3]), np.sin(rg[:, 3])
    q = o[:, None, :] - rg[:, :3]  # (R, m, 3)
    bound = rg[:, 4] + rg[:, 5]
    b = np.einsum("rmi,ri->rm", q, d)
    c = np.einsum("rmi,rmi->rm", q, q) - bound ** 2
    s0, s1 = _quadratic_interval(b, np.ones_like(b), c)
    a0 = q[..., 0] * cos_y + q[..., 1] * sin_y
    da = d[:, None, 0] * cos_y + d[:, None, 1] * sin_y
    x0, x1 = _slab(a0, da, -rg[:, 5], rg[:, 5])
    enter = np.maximum(np.maximum(s0, x0), 0.0)
    leave = np.minimum(np.minimum(s1, x1), t_max[:, None])
    ri, mi = np.nonzero(enter <= leave)
    if ri.size == 0:
        return out
    t, t_end = enter[ri, mi], leave[ri, mi]
    orig, dirs = o[ri], d[ri]
    rr = rg[mi]
    cy, sy = cos_y[mi], sin_y[mi]
    for _ in range(_MAX_STEPS):
        p = orig + t[:, None] * dirs - rr[:, :3]
        a, u, v = ring_local(p[:, 0], p[:, 1], p[:, 2], cy, sy)
        sd = torus_sd(a, u, v, rr[:, 4], rr[:, 5], NUMPY_OPS)
        hit = sd < tol
        if np.any(hit):
            np.minimum.at(out, ri[hit], t[hit])
        t = t + sd
        alive = ~hit & (t <= t_end)
        if not np.any(alive):
            ri = ri[:0]
            break
        ri, mi, t, t_end = ri[alive], mi[alive], t[alive], t_end[alive]
        orig, dirs, rr, cy, sy = orig[alive], dirs[alive], rr[alive], cy[alive], sy[alive]
    if ri.size:
        np.minimum.at(out, ri, t)
    return out


def _prepare(origins, dirs, max_dist, tol):
    o = as_points(origins, "origins")
    d = as_points(dirs, "dirs")
    if o.shape != d.shape:
        raise GeometryError(f"origins and dirs must have the same shape, got {o.shape}, {d.shape}")
    max_dist = as_positive(max_dist, "max_dist")
    tol = as_positive(tol, "tol")
    batch = o.shape[:-1]
    o, d = o.reshape(-1, 3), d.reshape(-1, 3)
    norm = np.linalg.norm(d, axis=1)
    if np.any(norm < 1e-12):
        raise GeometryError("dirs: every direction must be non-zero")
    return np.ascontiguousarray(o), np.ascontiguousarray(d / norm[:, None]), max_dist, tol, batch


def ray_cast(world: World, origins: np.ndarray, dirs: np.ndarray, max_dist: float = np.inf,
             *, bounds: bool = True, tol: float = RAY_TOL) -> np.ndarray:
    """Distance along each ray to the first obstacle surface.

    origins, dirs (..., 3) world frame (dirs normalised here; a zero direction is an error);
    returns (...) in [0, max_dist]: ``max_dist`` when no hit before it (inf by default),
    0 when the origin is inside an obstacle. ``bounds`` counts ground and ceiling.
    Exact for planes and columns, within ``tol`` for rings (module docstring). Compiled,
    single-threaded; :func:`ray_cast_reference` is the numpy version it is tested against.
    """
    from e2eplan.geometry import _kernels
    from e2eplan.geometry.sdf import _ring_params

    o, d, max_dist, tol, batch = _prepare(origins, dirs, max_dist, tol)
    out = np.empty(o.shape[0])
    _kernels.cast_rays(o, d, np.ascontiguousarray(world.columns), _ring_params(world.rings),
                       world.ceiling, bool(bounds), max_dist, tol, _MAX_STEPS, out)
    return out.reshape(batch)


def ray_cast_reference(world: World, origins: np.ndarray, dirs: np.ndarray,
                       max_dist: float = np.inf, *, bounds: bool = True, tol: float = RAY_TOL
                       ) -> np.ndarray:
    """Numpy version of :func:`ray_cast` (same arguments and result), vectorised over
    rays x obstacles in chunks."""
    o, d, max_dist, tol, batch = _prepare(origins, dirs, max_dist, tol)
    out = np.empty(o.shape[0])
    for s in range(0, o.shape[0], _CHUNK):
        oo, dd = o[s:s + _CHUNK], d[s:s + _CHUNK]
        best = least_over_bounds_and_columns(world, bounds, ray_cast_bounds, ray_cast_columns, oo, dd)
        best = np.minimum(best, max_dist)
        if world.rings.shape[0]:
            best = np.minimum(best, ray_cast_rings(world.rings, oo, dd, best, tol))
        out[s:s + _CHUNK] = best
    return out.reshape(batch)
