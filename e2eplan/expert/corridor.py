"""A corridor of axis-aligned boxes along a grid path, and the constraint points' boxes.

Boxes are unions of free grid cells (so each is safe by the grid's construction, and each is
verified against the exact geometry with :func:`e2eplan.geometry.boxes.boxes_intersect`,
ground and ceiling included). Box b is seeded on two consecutive chain cells, grown layer by
layer in ±x, ±y, ±z while free (at most ``box_max_half`` per axis), and covers a contiguous run
of the chain; box b + 1 starts on the last chain cell of box b, so consecutive boxes share at
least one whole cell (they overlap with positive volume).

Constraint points (Nλ of them) take the boxes in order: the path points at uniform arc-length
fractions j/Nλ (the last one the goal) are matched to boxes by dynamic programming — box index
non-decreasing, never skipping a box, starting in box 0 or 1 and ending in the last — so that
each point lies as deep as possible inside its box (:func:`assign_points`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from e2eplan.expert.grid import OccupancyGrid
from e2eplan.geometry import World


# A record of named arrays with their shapes (expert/io.py's ExpertTable has the same shape): fields, not
# shared logic, so `duplicates` pairs them and they stay.
@dataclass(frozen=True)
class Corridor:
    """B boxes along a path (world frame) with the part of the path each covers."""

    lo: np.ndarray
    """(B, 3) int64 first cell of each box per axis (inclusive)."""
    hi: np.ndarray
    """(B, 3) int64 last cell of each box per axis (inclusive)."""
    center: np.ndarray
    """(B, 3) box centres, m (world)."""
    half: np.ndarray
    """(B, 3) box half extents, m (world axes)."""
    first: np.ndarray
    """(B,) int64 index of the first chain cell each box covers."""
    last: np.ndarray
    """(B,) int64 index of the last chain cell each box covers (the first of the next box)."""

    def __len__(self) -> int:
        return int(self.lo.shape[0])


def build_corridor(grid: OccupancyGrid, chain: np.ndarray, box_max_half: float) -> Corridor:
    """Boxes along a free, face- or move-connected cell chain (M, 3) (see the module docstring)."""
    from e2eplan.expert import _kernels

    max_cells = np.full(3, max(1, int(np.floor(2.0 * box_max_half / grid.resolution + 1e-9))), np.int64)
    lo, hi, first, last = _kernels.box_chain(np.ascontiguousarray(grid.occ), np.ascontiguousarray(chain, dtype=np.int64), max_cells)
    center, half = grid.box_of(lo, hi)
    return Corridor(lo=lo, hi=hi, center=center, half=half, first=first, last=last)


def corridor_free(world: World, corridor: Corridor, drone_radius: float) -> np.ndarray:
    """(B,) bool: the box keeps more than ``drone_radius`` from every obstacle, the ground and the
    ceiling (exact geometry; conservative for rings)."""
    from e2eplan.geometry.boxes import boxes_intersect

    return ~boxes_intersect(world, corridor.center, corridor.half, inflate=drone_radius, bounds=True)


def boxes_overlap(center_a: np.ndarray, half_a: np.ndarray, center_b: np.ndarray, half_b: np.ndarray) -> np.ndarray:
    """(..., 3) boxes → (...) the width (m) of their intersection along its thinnest axis
    (negative when they are apart): > 0 means they overlap with positive volume."""
    lo = np.maximum(center_a - half_a, center_b - half_b)
    hi = np.minimum(center_a + half_a, center_b + half_b)
    return np.min(hi - lo, axis=-1)


def path_points(polyline: np.ndarray, n_points: int) -> np.ndarray:
    """Points (n_points, 3) at arc-length fractions j/n_points, j = 1..n_points, of a polyline (V, 3)."""
    polyline = np.asarray(polyline, dtype=np.float64)
    if polyline.shape[0] == 1:
        return np.repeat(polyline, n_points, axis=0)
    seg = np.linalg.norm(np.diff(polyline, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    s = cum[-1] * np.arange(1, n_points + 1) / n_points
    return np.stack([np.interp(s, cum, polyline[:, k]) for k in range(3)], axis=1)


def box_margin(points: np.ndarray, center: np.ndarray, half: np.ndarray) -> np.ndarray:
    """points (P, 3), boxes (B, 3) → (P, B) the depth of each point in each box: the smallest
    h − |p − c| over the axes (negative outside)."""
    return np.min(half[None] - np.abs(points[:, None, :] - center[None]), axis=-1)


def assign_points(margin: np.ndarray, cap: float = 1.0, outside_weight: float = 10.0) -> np.ndarray:
    """Box index (P,) of each of P constraint points, by dynamic programming over margin (P, B).

    The sequence starts in box 0 or 1, ends in the last box, and never decreases nor skips a
    box (b_{j+1} ∈ {b_j, b_j + 1}); among those it maximises Σ score(j, b_j) with
    score = min(margin, cap) inside and outside_weight · margin outside the box (ties
    resolved deterministically: a step is taken only when strictly better). Needs B ≤ P + 1 (the caller counts a longer corridor as a failure).
    """
    P, B = margin.shape
    if B == 0 or B > P + 1:
        raise ValueError(f"cannot assign {P} points to {B} boxes")
    score = np.where(margin >= 0.0, np.minimum(margin, cap), outside_weight * margin)
    best = np.full((P, B), -np.inf)
    came = np.zeros((P, B), np.int64)
    best[0, :min(2, B)] = score[0, :min(2, B)]
    for j in range(1, P):
        stay = best[j - 1]
        step = np.concatenate([[-np.inf], best[j - 1, :-1]])
        take_step = step > stay
        best[j] = np.where(take_step, step, stay) + score[j]
        came[j] = np.where(take_step, np.arange(B) - 1, np.arange(B))
    out = np.empty(P, np.int64)
    out[-1] = B - 1
    for j in range(P - 1, 0, -1):
        out[j - 1] = came[j, out[j]]
    return out
