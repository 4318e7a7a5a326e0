"""Where an episode starts and ends: one rule for the expert's recordings and the closed loop.

A pure library (numpy only): :func:`e2eplan.expert.planner.episode_endpoints` applies it with its
occupancy grid's clearance, :func:`e2eplan.sim.loop.endpoints` with the same figures from the
config (no grid needed).
"""

from __future__ import annotations

import numpy as np


def edge_endpoints(size: tuple[float, float, float], edge_offset: float, start_height: tuple[float, float],
                   threshold: float, resolution: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Start and global goal (3,) each, world frame: a random edge (−x, +x, −y, +y), the start
    ``edge_offset`` inside it at a uniform position along it, the goal likewise at the opposite
    edge; heights uniform in ``start_height``, clipped to [threshold + resolution,
    H − threshold − resolution] (the expert's grid: its free-cell clearance ``threshold`` plus one
    cell of ``resolution``, so the cells there are free of ground and ceiling); the mid height
    when that range is empty.

    Draws from ``rng`` in this order: the edge, the two positions along, the two heights.
    """
    W, L, H = size
    edge = int(rng.integers(4))
    z_lo = max(start_height[0], threshold + resolution)
    z_hi = min(start_height[1], H - threshold - resolution)
    if z_lo > z_hi:
        z_lo = z_hi = 0.5 * H
    along = L if edge < 2 else W
    off = edge_offset
    a_lo, a_hi = min(off, 0.5 * along), max(along - off, 0.5 * along)
    s_start, s_goal = rng.uniform(a_lo, a_hi, size=2)
    z_start, z_goal = rng.uniform(z_lo, z_hi, size=2)
    across = W if edge < 2 else L
    n_start = off if edge % 2 == 0 else across - off
    n_goal = across - n_start
    if edge < 2:
        return np.array([n_start, s_start, z_start]), np.array([n_goal, s_goal, z_goal])
    return np.array([s_start, n_start, z_start]), np.array([s_goal, n_goal, z_goal])
