"""Occupancy grid of a world, inflated by the drone radius, for the expert's path search.

Cubic cells of edge ``resolution`` tile the box [0, W] × [0, L] × [0, ceiling] from the origin
(0, 0, 0); cell (i, j, k) is the closed cube origin + resolution · ([i, i+1] × [j, j+1] × [k, k+1]).
A cell is **free** when the exact signed distance (ground and ceiling included) at its centre
is at least

    threshold = drone_radius + half diagonal (√3/2 · resolution) + margin.

Signed distances are 1-Lipschitz, so every point of a free cell keeps at least
drone_radius + margin from every obstacle: any box made of free cells is safe by construction
(the corridor still verifies each box against the exact geometry).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from e2eplan.geometry import World


@dataclass(frozen=True)
class OccupancyGrid:
    """A boolean occupancy grid (True occupied) with its placement in the world frame."""

    occ: np.ndarray
    """(nx, ny, nz) bool, True where the cell is occupied (too close to an obstacle)."""
    resolution: float
    """Cell edge length, m."""
    threshold: float
    """Least signed distance (m) at the centre of a free cell."""
    origin: np.ndarray
    """(3,) world position of the corner of cell (0, 0, 0)."""

    @property
    def shape(self) -> tuple[int, int, int]:
        return tuple(int(s) for s in self.occ.shape)  # type: ignore[return-value]

    def cell_of(self, p_world: np.ndarray) -> np.ndarray:
        """Points (..., 3) → the cells (..., 3) int64 containing them, clipped into the grid."""
        idx = np.floor((np.asarray(p_world, dtype=np.float64) - self.origin) / self.resolution)
        return np.clip(idx, 0, np.array(self.shape) - 1).astype(np.int64)

    def center_of(self, cells: np.ndarray) -> np.ndarray:
        """Cells (..., 3) → their centres (..., 3) in the world."""
        return self.origin + (np.asarray(cells, dtype=np.float64) + 0.5) * self.resolution

    def box_of(self, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Inclusive cell bounds lo, hi (..., 3) → box centre and half extents (..., 3), world."""
        lo = np.asarray(lo, dtype=np.float64)
        hi = np.asarray(hi, dtype=np.float64)
        center = self.origin + 0.5 * (lo + hi + 1.0) * self.resolution
        half = 0.5 * (hi - lo + 1.0) * self.resolution
        return center, half

    def is_free(self, cells: np.ndarray) -> np.ndarray:
        """Cells (..., 3) → (...) bool, False for cells outside the grid."""
        c = np.asarray(cells, dtype=np.int64)
        inside = np.all((c >= 0) & (c < np.array(self.shape)), axis=-1)
        cc = np.clip(c, 0, np.array(self.shape) - 1)
        return inside & ~self.occ[cc[..., 0], cc[..., 1], cc[..., 2]]


def free_threshold(drone_radius: float, resolution: float, margin: float) -> float:
    """Least centre clearance of a free cell: drone_radius + √3/2 · resolution + margin."""
    return float(drone_radius) + 0.5 * np.sqrt(3.0) * float(resolution) + float(margin)


def build_grid(world: World, resolution: float, drone_radius: float, margin: float = 0.0) -> OccupancyGrid:
    """The occupancy grid of ``world`` (see the module docstring), from
    :func:`e2eplan.geometry.occupancy_grid` (conservative, ground and ceiling included).

    Cells that stick out of the map (a size not a multiple of the resolution) are occupied too,
    so that paths stay inside [0, W] × [0, L].
    """
    from e2eplan.geometry import occupancy_grid

    occ, origin = occupancy_grid(world, resolution, float(drone_radius) + float(margin), conservative=True,
                                 bounds=True)
    for axis in (0, 1):
        beyond = origin[axis] + (np.arange(occ.shape[axis]) + 1) * resolution > world.size[axis] + 1e-9
        if beyond.any():
            sl: list = [slice(None)] * 3
            sl[axis] = beyond
            occ[tuple(sl)] = True
    return OccupancyGrid(occ=np.ascontiguousarray(occ), resolution=float(resolution),
                         threshold=free_threshold(drone_radius, resolution, margin), origin=np.asarray(origin, dtype=np.float64))


def nearest_free(grid: OccupancyGrid, p_world: np.ndarray, radius: float,
                 lo: np.ndarray | None = None, hi: np.ndarray | None = None) -> np.ndarray | None:
    """The free cell (3,) whose centre is nearest to ``p_world`` within ``radius`` (m), or None.

    Optionally restricted to the inclusive cell window [lo, hi]. Ties go to the lowest flat
    index, so the answer is deterministic.
    """
    p = np.asarray(p_world, dtype=np.float64)
    r_cells = int(np.ceil(radius / grid.resolution)) + 1
    c = grid.cell_of(p)
    shape = np.array(grid.shape)
    a = np.maximum(c - r_cells, 0 if lo is None else np.maximum(lo, 0))
    b = np.minimum(c + r_cells, shape - 1 if hi is None else np.minimum(hi, shape - 1))
    if np.any(b < a):
        return None
    block = grid.occ[a[0]:b[0] + 1, a[1]:b[1] + 1, a[2]:b[2] + 1]
    free = np.argwhere(~block)
    if free.shape[0] == 0:
        return None
    cells = free + a
    d = np.linalg.norm(grid.center_of(cells) - p, axis=1)
    ok = d <= radius + 1e-12
    if not np.any(ok):
        return None
    d = np.where(ok, d, np.inf)
    return cells[int(np.argmin(d))]
