"""Exact signed distances from points to the obstacles of a world (numpy).

Obstacles (DESIGN §3): vertical capped cylinders (columns), upright solid tori (rings), the
ground half-space z <= 0 and the ceiling half-space z >= size[2]. Every per-obstacle distance is
the exact Euclidean signed distance (negative inside); the world distance is their minimum, which
is exact outside the union of obstacles (inside, it is the deepest single-obstacle value).

Two implementations of the world distance, tested equal:

- :func:`signed_distance_reference` — brute force over all obstacles with the shared formulas
  (``formulas.py``), chunked over points; the readable reference.
- :func:`signed_distance` — the fast path: a compiled kernel that, for a point inside the world's
  box, visits only the obstacles listed for its grid cell (:class:`SdfIndex`). A cell lists every
  obstacle whose distance at the cell centre is within ``2 * half_diagonal`` of the smallest one
  there; since every exact SDF is 1-Lipschitz, no unlisted obstacle can be the nearest for any
  point of the cell, so the result is exact, not approximate. Points outside the box use brute
  force.

Nearest-obstacle ids used here: 0..n-1 columns, n..n+m-1 rings, -1 ground, -2 ceiling, -3 none.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from e2eplan.geometry.checks import GeometryError, as_points
from e2eplan.geometry.formulas import NUMPY_OPS, column_sd, ring_local, torus_sd
from e2eplan.geometry.world import World

GROUND_ID = -1
CEILING_ID = -2
NONE_ID = -3

_CHUNK = 1 << 14  # points per chunk of the brute-force reference
_INDEX_TARGET_CELLS = 16_000
_INDEX_MIN_CELL = 0.25


# --------------------------------------------------------------------------- per kind


def sd_columns(columns: np.ndarray, p_world: np.ndarray) -> np.ndarray:
    """Signed distance of points to each column. columns (n, 4); p_world (..., 3) -> (..., n)."""
    cols = np.asarray(columns, dtype=np.float64).reshape(-1, 4)
    p = np.asarray(p_world, dtype=np.float64)[..., None, :]
    return column_sd(p[..., 0] - cols[:, 0], p[..., 1] - cols[:, 1], p[..., 2],
                     cols[:, 2], cols[:, 3], NUMPY_OPS)


def sd_rings(rings: np.ndarray, p_world: np.ndarray) -> np.ndarray:
    """Signed distance of points to each ring (solid torus). rings (m, 6); p_world (..., 3)
    -> (..., m)."""
    rg = np.asarray(rings, dtype=np.float64).reshape(-1, 6)
    p = np.asarray(p_world, dtype=np.float64)[..., None, :]
    a, u, v = ring_local(p[..., 0] - rg[:, 0], p[..., 1] - rg[:, 1], p[..., 2] - rg[:, 2],
                         np.cos(rg[:, 3]), np.sin(rg[:, 3]))
    return torus_sd(a, u, v, rg[:, 4], rg[:, 5], NUMPY_OPS)


def sd_ground(p_world: np.ndarray) -> np.ndarray:
    """Signed distance to the ground half-space z <= 0: (..., 3) -> (...)."""
    return np.asarray(p_world, dtype=np.float64)[..., 2].copy()


def sd_ceiling(ceiling: float, p_world: np.ndarray) -> np.ndarray:
    """Signed distance to the ceiling half-space z >= ceiling: (..., 3) -> (...)."""
    return float(ceiling) - np.asarray(p_world, dtype=np.float64)[..., 2]


def sd_obstacles(world: World, p_world: np.ndarray) -> np.ndarray:
    """Signed distance to every column then every ring: (..., 3) -> (..., n + m)."""
    return np.concatenate([sd_columns(world.columns, p_world), sd_rings(world.rings, p_world)],
                          axis=-1)


# --------------------------------------------------------------------------- reference


def signed_distance_reference(world: World, p_world: np.ndarray, *, bounds: bool = True
                              ) -> np.ndarray:
    """Brute-force world signed distance (min over all obstacles): (..., 3) -> (...).

    ``bounds`` includes the ground and the ceiling. +inf where there is no obstacle at all.
    """
    p = as_points(p_world)
    flat = p.reshape(-1, 3)
    out = np.full(flat.shape[0], np.inf)
    for s in range(0, flat.shape[0], _CHUNK):
        q = flat[s:s + _CHUNK]
        d = sd_obstacles(world, q)
        best = d.min(axis=1) if d.shape[1] else np.full(q.shape[0], np.inf)
        if bounds:
            best = np.minimum(best, np.minimum(sd_ground(q), sd_ceiling(world.ceiling, q)))
        out[s:s + _CHUNK] = best
    return out.reshape(p.shape[:-1])


# --------------------------------------------------------------------------- fast path


@dataclass(frozen=True)
class SdfIndex:
    """Per-cell candidate obstacles over the world box [0, W] x [0, L] x [0, ceiling].

    origin (3,), cell (edge length, m), dims (3,) cells per axis; cell (i, j, k) has flat id
    (i * ny + j) * nz + k and candidates ``items[start[id]:start[id + 1]]`` (obstacle ids).
    ``bounds`` records whether the ground and ceiling took part in the pruning.
    """

    origin: np.ndarray
    cell: float
    dims: np.ndarray
    start: np.ndarray
    items: np.ndarray
    bounds: bool

    @property
    def mean_candidates(self) -> float:
        return float(self.items.size) / max(1, self.start.size - 1)


def build_sdf_index(world: World, *, bounds: bool = True, cell: float | None = None
                    ) -> SdfIndex:
    """Candidate lists for :func:`signed_distance` (exact pruning, see the module docstring).

    ``cell``: edge length of the cubic cells; default chosen for about 16k cells.
    """
    size = world.size
    if np.any(size <= 0):
        raise GeometryError(f"world size must be positive, got {size.tolist()}")
    if cell is None:
        cell = max(_INDEX_MIN_CELL, float(np.prod(size) / _INDEX_TARGET_CELLS) ** (1.0 / 3.0))
    dims = np.maximum(1, np.ceil(size / cell - 1e-9)).astype(np.int64)
    origin = np.zeros(3)
    axes = [origin[i] + (np.arange(dims[i]) + 0.5) * cell for i in range(3)]
    centres = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    slack = 2.0 * (0.5 * np.sqrt(3.0) * cell) + 1e-9
    from e2eplan.geometry import _kernels

    start, items = _kernels.cell_candidates(np.ascontiguousarray(centres),
                                            np.ascontiguousarray(world.columns),
                                            _ring_params(world.rings), world.ceiling,
                                            bool(bounds), slack)
    return SdfIndex(origin=origin, cell=float(cell), dims=dims, start=start, items=items,
                    bounds=bool(bounds))


def _fingerprint(world: World) -> int:
    return hash((world.columns.tobytes(), world.rings.tobytes(), world.size.tobytes()))


def cached_index(world: World, *, bounds: bool = True) -> SdfIndex:
    """The world's :class:`SdfIndex`, built once and kept on the instance (rebuilt if the
    world's arrays were changed in place)."""
    cache = world.__dict__.get("_geometry_cache")
    fp = _fingerprint(world)
    if cache is None or cache["fingerprint"] != fp:
        cache = {"fingerprint": fp}
        object.__setattr__(world, "_geometry_cache", cache)
    key = ("sdf_index", bool(bounds))
    if key not in cache:
        cache[key] = build_sdf_index(world, bounds=bounds)
    return cache[key]


def _ring_params(rings: np.ndarray) -> np.ndarray:
    """(m, 6) -> (m, 7) rows cx, cy, cz, cos yaw, sin yaw, R, r (the kernel's layout)."""
    r = np.asarray(rings, dtype=np.float64).reshape(-1, 6)
    return np.ascontiguousarray(np.column_stack(
        [r[:, 0], r[:, 1], r[:, 2], np.cos(r[:, 3]), np.sin(r[:, 3]), r[:, 4], r[:, 5]]))


def signed_distance_nearest(world: World, p_world: np.ndarray, *, bounds: bool = True,
                            index: SdfIndex | None = None) -> tuple[np.ndarray, np.ndarray]:
    """World signed distance (...) and the id of the nearest obstacle (...) int64
    (0..n-1 columns, n..n+m-1 rings, -1 ground, -2 ceiling, -3 none). Fast path."""
    from e2eplan.geometry import _kernels

    p = as_points(p_world)
    if index is None:
        index = cached_index(world, bounds=bounds)
    elif index.bounds != bool(bounds):
        raise GeometryError(f"index was built with bounds={index.bounds}, called with {bounds}")
    flat = np.ascontiguousarray(p.reshape(-1, 3))
    d = np.empty(flat.shape[0])
    ids = np.empty(flat.shape[0], dtype=np.int64)
    _kernels.world_sdf(flat, np.ascontiguousarray(world.columns), _ring_params(world.rings),
                       world.ceiling, bool(bounds), index.origin, index.cell, index.dims,
                       index.start, index.items, d, ids)
    return d.reshape(p.shape[:-1]), ids.reshape(p.shape[:-1])


def signed_distance(world: World, p_world: np.ndarray, *, bounds: bool = True) -> np.ndarray:
    """Exact world signed distance (min over obstacles, negative inside): (..., 3) -> (...).

    ``bounds`` (default) counts the ground z = 0 and the ceiling z = size[2] as obstacles.
    +inf where the world has no obstacle at all. Compiled, single-threaded; the first call
    compiles the kernel (cached on disk) and builds the world's :class:`SdfIndex`.
    """
    return signed_distance_nearest(world, p_world, bounds=bounds)[0]


# --------------------------------------------------------------------------- gradients


def _column_grad(p: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """Gradient of ``column_sd`` at p (K, 3) for paired columns (K, 4) -> (K, 3), unit length.
    On the axis the radial direction is taken as +x; at mid-height z as +z."""
    dx, dy = p[:, 0] - cols[:, 0], p[:, 1] - cols[:, 1]
    rho = np.hypot(dx, dy)
    on_axis = rho < 1e-12
    safe = np.where(on_axis, 1.0, rho)
    nx = np.where(on_axis, 1.0, dx / safe)
    ny = np.where(on_axis, 0.0, dy / safe)
    half = 0.5 * cols[:, 3]
    zsign = np.where(p[:, 2] >= half, 1.0, -1.0)
    d_r = rho - cols[:, 2]
    d_z = np.abs(p[:, 2] - half) - half
    er, ez = np.maximum(d_r, 0.0), np.maximum(d_z, 0.0)
    norm = np.hypot(er, ez)
    outside = norm > 0.0
    safe_n = np.where(outside, norm, 1.0)
    radial_in = d_r >= d_z
    gr = np.where(outside, er / safe_n, np.where(radial_in, 1.0, 0.0))
    gz = np.where(outside, ez / safe_n, np.where(radial_in, 0.0, 1.0))
    return np.stack([gr * nx, gr * ny, gz * zsign], axis=-1)


def _ring_grad(p: np.ndarray, rings: np.ndarray) -> np.ndarray:
    """Gradient of ``torus_sd`` at p (K, 3) for paired rings (K, 6) -> (K, 3), unit length.
    At the ring centre the in-plane direction is taken as +z; on the tube-centre circle as
    the outward in-plane direction."""
    c, s = np.cos(rings[:, 3]), np.sin(rings[:, 3])
    q = p - rings[:, :3]
    a, u, v = ring_local(q[:, 0], q[:, 1], q[:, 2], c, s)
    rho = np.hypot(u, v)
    at_centre = rho < 1e-12
    safe = np.where(at_centre, 1.0, rho)
    wu = np.where(at_centre, 0.0, u / safe)
    wv = np.where(at_centre, 1.0, v / safe)
    sr = rho - rings[:, 4]
    norm = np.hypot(sr, a)
    on_core = norm < 1e-12
    safe_n = np.where(on_core, 1.0, norm)
    g_plane = np.where(on_core, 1.0, sr / safe_n)
    g_axis = np.where(on_core, 0.0, a / safe_n)
    gx = g_axis * c + g_plane * wu * (-s)
    gy = g_axis * s + g_plane * wu * c
    gz = g_plane * wv
    return np.stack([gx, gy, gz], axis=-1)


def signed_distance_and_grad(world: World, p_world: np.ndarray, *, bounds: bool = True
                             ) -> tuple[np.ndarray, np.ndarray]:
    """World signed distance (...) and its gradient (..., 3): the unit gradient of the nearest
    obstacle's exact SDF (a subgradient where two obstacles tie or on an axis). Zero gradient
    where there is no obstacle."""
    p = as_points(p_world)
    d, ids = signed_distance_nearest(world, p, bounds=bounds)
    flat = p.reshape(-1, 3)
    ids_f = ids.reshape(-1)
    grad = np.zeros_like(flat)
    n = world.columns.shape[0]
    grad[ids_f == GROUND_ID, 2] = 1.0
    grad[ids_f == CEILING_ID, 2] = -1.0
    sel = (ids_f >= 0) & (ids_f < n)
    if np.any(sel):
        grad[sel] = _column_grad(flat[sel], world.columns[ids_f[sel]])
    sel = ids_f >= n
    if np.any(sel):
        grad[sel] = _ring_grad(flat[sel], world.rings[ids_f[sel] - n])
    return d, grad.reshape(p.shape)
