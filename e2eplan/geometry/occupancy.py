"""Inflated occupancy grid of a world for grid search (the expert's A* / JPS).

Cell (i, j, k) is the cube of edge ``resolution`` with centre
``origin + (i + 0.5, j + 0.5, k + 0.5) * resolution``; the grid covers [0, W] x [0, L] x z_range
(rounded up to whole cells). A cell is occupied when the world signed distance at its centre is
below ``inflate`` (+ half the cell diagonal with ``conservative=True``, which then guarantees
that every point of a free cell has clearance >= inflate). Computed per obstacle inside its
inflated bounding box, with the same formulas as :func:`e2eplan.geometry.sdf.sd_columns` /
``sd_rings``.
"""

from __future__ import annotations

import numpy as np

from e2eplan.geometry.checks import GeometryError, as_nonnegative_finite, as_positive
from e2eplan.geometry.sdf import sd_columns, sd_rings
from e2eplan.geometry.world import World

_MAX_CELLS = 200_000_000


def grid_shape(world: World, resolution: float, z_range: tuple[float, float] | None = None
               ) -> tuple[tuple[int, int, int], np.ndarray]:
    """(nx, ny, nz) and origin (3,) of the occupancy grid (see the module docstring)."""
    res = as_positive(resolution, "resolution")
    z0, z1 = (0.0, world.ceiling) if z_range is None else (float(z_range[0]), float(z_range[1]))
    if not (np.isfinite(z0) and np.isfinite(z1) and z1 > z0):
        raise GeometryError(f"z_range: expected (z0, z1) with z1 > z0, got {z_range}")
    ext = np.array([world.size[0], world.size[1], z1 - z0])
    dims = np.maximum(1, np.ceil(ext / res - 1e-9)).astype(int)
    if int(np.prod(dims)) > _MAX_CELLS:
        raise GeometryError(f"occupancy grid of {dims.tolist()} cells is too large "
                            f"(resolution {res} m)")
    return (int(dims[0]), int(dims[1]), int(dims[2])), np.array([0.0, 0.0, z0])


def cell_centres(origin: np.ndarray, resolution: float, shape: tuple[int, int, int]
                 ) -> list[np.ndarray]:
    """Centre coordinates along x, y, z: three 1-D arrays."""
    return [origin[i] + (np.arange(shape[i]) + 0.5) * resolution for i in range(3)]


def _index_range(lo: float, hi: float, o: float, res: float, n: int) -> slice:
    """Cells whose centre lies in [lo, hi]."""
    i0 = max(0, int(np.ceil((lo - o) / res - 0.5)))
    i1 = min(n, int(np.floor((hi - o) / res - 0.5)) + 1)
    return slice(i0, max(i0, i1))


def occupancy_grid(world: World, resolution: float, inflate: float, *,
                   z_range: tuple[float, float] | None = None, conservative: bool = False,
                   bounds: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Occupied cells of the world inflated by ``inflate``.

    Returns occ (nx, ny, nz) bool, True where signed_distance(cell centre) < threshold, with
    threshold = inflate (+ sqrt(3)/2 * resolution if ``conservative``), and origin (3,), the
    grid's minimum corner. ``bounds`` counts ground and ceiling; ``z_range`` (z0, z1) restricts
    the grid's height (default (0, ceiling)).
    """
    inflate = as_nonnegative_finite(inflate, "inflate")
    shape, origin = grid_shape(world, resolution, z_range)
    res = float(resolution)
    thr = inflate + (0.5 * np.sqrt(3.0) * res if conservative else 0.0)
    xs, ys, zs = cell_centres(origin, res, shape)
    occ = np.zeros(shape, dtype=bool)
    if bounds:
        occ[:, :, (zs < thr) | (world.ceiling - zs < thr)] = True
    for col in world.columns:
        reach = col[2] + thr
        sx = _index_range(col[0] - reach, col[0] + reach, origin[0], res, shape[0])
        sy = _index_range(col[1] - reach, col[1] + reach, origin[1], res, shape[1])
        sz = _index_range(-thr, col[3] + thr, origin[2], res, shape[2])
        if sx.start == sx.stop or sy.start == sy.stop or sz.start == sz.stop:
            continue
        p = np.stack(np.meshgrid(xs[sx], ys[sy], zs[sz], indexing="ij"), axis=-1)
        occ[sx, sy, sz] |= sd_columns(col[None], p)[..., 0] < thr
    for ring in world.rings:
        c, s = abs(np.cos(ring[3])), abs(np.sin(ring[3]))
        axial, radial = ring[5] + thr, ring[4] + ring[5] + thr
        hx, hy = c * axial + s * radial, s * axial + c * radial
        sx = _index_range(ring[0] - hx, ring[0] + hx, origin[0], res, shape[0])
        sy = _index_range(ring[1] - hy, ring[1] + hy, origin[1], res, shape[1])
        sz = _index_range(ring[2] - radial, ring[2] + radial, origin[2], res, shape[2])
        if sx.start == sx.stop or sy.start == sy.stop or sz.start == sz.stop:
            continue
        p = np.stack(np.meshgrid(xs[sx], ys[sy], zs[sz], indexing="ij"), axis=-1)
        occ[sx, sy, sz] |= sd_rings(ring[None], p)[..., 0] < thr
    return occ, origin
