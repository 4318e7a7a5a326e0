"""The voxel traversal (3-D DDA, Amanatides & Woo): the face-connected voxels a segment crosses.

One walk, written once, compiled (numba) and inlined where it is used:

- the classical planner's map (:mod:`e2eplan.sim.planners.voxel_map`) walks each depth ray from
  the camera to its return through voxels of edge ``res`` placed at ``origin``;
- the expert's line of sight and path rasterisation (:mod:`e2eplan.expert._kernels`) walk from the
  centre of one cell to the centre of another (:func:`traverse`: unit cells at the origin, so the
  first boundary is half a cell away and t advances by 1 / |b − a| per cell on each axis).

The segment is a + t·(b − a), t ∈ [0, 1]; per axis, ``t_next`` is the t of the next voxel boundary
and ``t_delta`` the t between two boundaries. Each step moves along the axis whose boundary comes
first. A tie (the segment through an edge or a corner of a voxel) is broken by ``lower_first``:
True steps the lower axis first (x before y before z: the expert's rule), False the higher one (the
map's rule). The two rules are kept as they were before they met here, so that neither the expert's
paths nor the classical map change by a bit.

The helpers are ``inline="always"``: a helper called per voxel stepped cost ~25 ns a step in the
map's fusion (``benchmarks/bench_classical.py``); inlined, the walk compiles into the caller's loop.
"""

from __future__ import annotations

import math

import numpy as np

from e2eplan.kernel import kernel


@kernel(inline="always")
def voxel_of(x, y, z, ox, oy, oz, res):
    """Index (ix, iy, iz) of the voxel holding the point (x, y, z); (ox, oy, oz) the grid's origin."""
    return int(math.floor((x - ox) / res)), int(math.floor((y - oy) / res)), int(math.floor((z - oz) / res))


@kernel(inline="always")
def axis_setup(a, b, origin, res, i):
    """Set-up along one axis of the segment a → b that starts in voxel ``i``:
    (step ∈ {−1, 0, 1}, t_next, t_delta); a zero extent gives (0, inf, inf)."""
    d = b - a
    if d > 0:
        return 1, ((i + 1) * res + origin - a) / d, res / d
    if d < 0:
        return -1, (i * res + origin - a) / d, -res / d
    return 0, np.inf, np.inf


@kernel(inline="always")
def walk_step(ix, iy, iz, tx, ty, tz, sx, sy, sz, dx, dy, dz, lower_first):
    """One step of the walk: the voxel (ix, iy, iz) and boundary times (tx, ty, tz) after crossing
    the first boundary; steps (sx, sy, sz) and t_deltas (dx, dy, dz) from :func:`axis_setup`.
    Ties go to the lower axis when ``lower_first``, else to the higher one (module docstring)."""
    if lower_first:
        k = 0
        t = tx
        if ty < t:
            k = 1
            t = ty
        if tz < t:
            k = 2
    elif tx < ty:
        k = 0 if tx < tz else 2
    else:
        k = 1 if ty < tz else 2
    if k == 0:
        return ix + sx, iy, iz, tx + dx, ty, tz
    if k == 1:
        return ix, iy + sy, iz, tx, ty + dy, tz
    return ix, iy, iz + sz, tx, ty, tz + dz


@kernel()
def traverse(a, b, out):
    """Face-connected cells crossed by the segment between the centres of cells a and b (3D DDA).

    a, b (3,) int64; out (≥ |b − a|₁ + 1, 3) int64 receives the cells from a to b. At a tie
    (the segment through an edge or corner) the lower axis steps first. Returns the count.
    """
    ix, iy, iz = a[0], a[1], a[2]
    sx, tx, dx = axis_setup(ix + 0.5, b[0] + 0.5, 0.0, 1.0, ix)
    sy, ty, dy = axis_setup(iy + 0.5, b[1] + 0.5, 0.0, 1.0, iy)
    sz, tz, dz = axis_setup(iz + 0.5, b[2] + 0.5, 0.0, 1.0, iz)
    n = abs(b[0] - ix) + abs(b[1] - iy) + abs(b[2] - iz)
    out[0, 0] = ix
    out[0, 1] = iy
    out[0, 2] = iz
    for i in range(1, n + 1):
        ix, iy, iz, tx, ty, tz = walk_step(ix, iy, iz, tx, ty, tz, sx, sy, sz, dx, dy, dz, True)
        out[i, 0] = ix
        out[i, 1] = iy
        out[i, 2] = iz
    return n + 1
