"""Path search on the occupancy grid: A* (26-connected, no corner cutting) and path shortening.

The kernels are in :mod:`e2eplan.expert._kernels` (numba). Costs are in metres here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from e2eplan.expert.grid import OccupancyGrid


@dataclass(frozen=True)
class SearchResult:
    """A grid path or its absence."""

    path: np.ndarray
    """(K, 3) int64 cells from start to goal; (0, 3) when there is no path."""
    cost: float
    """Path length (m) along cell centres; inf when there is no path."""
    expanded: int
    """Nodes A* expanded (a measure of the work done)."""

    @property
    def found(self) -> bool:
        return self.path.shape[0] > 0


def search_window(grid: OccupancyGrid, a_cell: np.ndarray, b_cell: np.ndarray, margin: float) -> tuple[np.ndarray, np.ndarray]:
    """Inclusive cell window: the bounding box of two cells grown by ``margin`` (m) in x and y,
    the full grid in z, clipped to the grid → lo, hi (3,) int64."""
    m = int(np.ceil(margin / grid.resolution))
    shape = np.array(grid.shape, dtype=np.int64)
    lo = np.minimum(a_cell, b_cell) - np.array([m, m, 0])
    hi = np.maximum(a_cell, b_cell) + np.array([m, m, 0])
    lo[2], hi[2] = 0, shape[2] - 1
    return np.maximum(lo, 0).astype(np.int64), np.minimum(hi, shape - 1).astype(np.int64)


def astar(occ: np.ndarray, start: np.ndarray, goal: np.ndarray, lo: np.ndarray | None = None,
          hi: np.ndarray | None = None, resolution: float = 1.0) -> SearchResult:
    """Optimal 26-connected path between cells ``start`` and ``goal`` (3,) of ``occ`` (nx, ny, nz)
    bool (True occupied), confined to the inclusive window [lo, hi] (default: the whole grid).

    A diagonal move is allowed only when every cell of its bounding box is free (no corner
    cutting). Edge lengths 1, √2, √3 cells times ``resolution``.
    """
    from e2eplan.expert import _kernels

    occ = np.ascontiguousarray(occ, dtype=np.bool_)
    shape = np.array(occ.shape, dtype=np.int64)
    lo = np.zeros(3, np.int64) if lo is None else np.asarray(lo, dtype=np.int64)
    hi = shape - 1 if hi is None else np.asarray(hi, dtype=np.int64)
    # contiguous int64 cells: one compiled signature whatever slice the caller passes
    cells = [np.ascontiguousarray(a, dtype=np.int64) for a in (start, goal, lo, hi)]
    path, cost, expanded = _kernels.astar(occ, *cells)
    return SearchResult(path=path, cost=float(cost) * resolution, expanded=int(expanded))


def shorten_path(occ: np.ndarray, path: np.ndarray) -> np.ndarray:
    """Greedy line-of-sight shortening: the indices (V,) of the kept vertices of ``path`` (K, 3).

    Two vertices are in sight when every cell the segment between their centres crosses (3D
    DDA, face-connected) is free; the first and last vertex are always kept.
    """
    from e2eplan.expert import _kernels

    path = np.ascontiguousarray(path, dtype=np.int64)
    if path.shape[0] == 0:
        return np.zeros(0, np.int64)
    return _kernels.shorten(np.ascontiguousarray(occ, dtype=np.bool_), path)


def rasterize(vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cells crossed by the polyline through the centres of ``vertices`` (V, 3), face-connected.

    → chain (M, 3) int64 and segment (M,) int64: the segment (0..V−2) each cell came from (the
    first cell belongs to segment 0).
    """
    from e2eplan.expert import _kernels

    vertices = np.asarray(vertices, dtype=np.int64)
    if vertices.shape[0] == 1:
        return vertices.copy(), np.zeros(1, np.int64)
    chains, segs = [vertices[:1]], [np.zeros(1, np.int64)]
    for s in range(vertices.shape[0] - 1):
        a, b = vertices[s], vertices[s + 1]
        buf = np.empty((int(np.abs(b - a).sum()) + 1, 3), np.int64)
        n = _kernels.traverse(a, b, buf)
        chains.append(buf[1:n])
        segs.append(np.full(n - 1, s, np.int64))
    return np.concatenate(chains), np.concatenate(segs)
