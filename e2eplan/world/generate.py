"""Random worlds of columns and rings (DESIGN §3), by rejection sampling of footprints.

Each obstacle's footprint on the ground plane is a capsule: a column is a disc (a segment of
length 0), an upright ring a segment of length 2(R + r) along its in-plane horizontal direction
with radius r. Two obstacles are accepted together when their footprints keep ``min_gap``.
"""

from __future__ import annotations

import numpy as np

from e2eplan.geometry import World
from e2eplan.world.config import GenWorldsConfig



def world_seed(seed: int, index: int) -> np.random.SeedSequence:
    """The seed sequence of world ``index``: independent of how worlds are spread over workers."""
    return np.random.SeedSequence([int(seed), int(index)])


def world_names(count: int) -> list[str]:
    """Zero-padded names whose sorted order is the index order."""
    width = max(4, len(str(count - 1)))
    return [f"world_{i:0{width}d}" for i in range(count)]


def assign_splits(count: int, val_fraction: float, test_fraction: float, seed: int) -> list[str]:
    """Split of each world: a seeded permutation, the first share test, the next val, rest train.

    A non-zero fraction gets at least one world when there are at least three worlds.
    """
    def share(frac: float) -> int:
        n = int(round(frac * count))
        if frac > 0 and n == 0 and count >= 3:
            n = 1
        return n

    n_test, n_val = share(test_fraction), share(val_fraction)
    n_test = min(n_test, count - 1) if count > 1 else 0
    n_val = min(n_val, count - 1 - n_test) if count > 1 else 0
    order = np.random.default_rng(np.random.SeedSequence([int(seed), 0x5B1D])).permutation(count)
    split = ["train"] * count
    for rank, i in enumerate(order):
        if rank < n_test:
            split[i] = "test"
        elif rank < n_test + n_val:
            split[i] = "val"
    return split


def _segment_distance(a0: np.ndarray, a1: np.ndarray, b0: np.ndarray, b1: np.ndarray) -> np.ndarray:
    """Distance between 2-D segments a0a1 (2,) and b0b1 (K, 2) each → (K,)."""

    def point_seg(p: np.ndarray, s0: np.ndarray, s1: np.ndarray) -> np.ndarray:
        d = s1 - s0
        dd = np.sum(d * d, axis=-1)
        t = np.where(dd > 0, np.sum((p - s0) * d, axis=-1) / np.where(dd > 0, dd, 1.0), 0.0)
        t = np.clip(t, 0.0, 1.0)
        return np.linalg.norm(p - (s0 + t[..., None] * d), axis=-1)

    def cross(u: np.ndarray, v: np.ndarray) -> np.ndarray:
        return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]

    a0b = np.broadcast_to(a0, b0.shape)
    a1b = np.broadcast_to(a1, b0.shape)
    dist = np.minimum.reduce(
        [point_seg(a0b, b0, b1), point_seg(a1b, b0, b1), point_seg(b0, a0b, a1b), point_seg(b1, a0b, a1b)]
    )
    # proper crossing → 0
    d1, d2 = cross(b1 - b0, a0b - b0), cross(b1 - b0, a1b - b0)
    d3, d4 = cross(a1b - a0b, b0 - a0b), cross(a1b - a0b, b1 - a0b)
    crossing = (d1 * d2 < 0) & (d3 * d4 < 0)
    return np.where(crossing, 0.0, dist)


def generate_world(cfg: GenWorldsConfig, index: int) -> World:
    """World ``index`` of the configuration: the same arrays for the same (seed, index)."""
    rng = np.random.default_rng(world_seed(cfg.seed, index))
    W, L, ceiling, band = cfg.width, cfg.length, cfg.ceiling, cfg.edge_band
    area = (W - 2 * band) * (L - 2 * band)
    n_columns = int(rng.poisson(cfg.column_density * area)) if cfg.column_density > 0 else 0
    n_rings = int(rng.poisson(cfg.ring_density * area)) if cfg.ring_density > 0 else 0

    seg0 = np.zeros((0, 2))
    seg1 = np.zeros((0, 2))
    radius = np.zeros(0)
    columns: list[list[float]] = []
    rings: list[list[float]] = []
    kinds = ["ring"] * n_rings + ["column"] * n_columns  # rings first: they are the larger footprints
    for kind in kinds:
        for _ in range(cfg.max_tries):
            if kind == "column":
                rad = rng.uniform(*cfg.column_radius)
                x = rng.uniform(band + rad, W - band - rad)
                y = rng.uniform(band + rad, L - band - rad)
                height = min(rng.uniform(*cfg.column_height), ceiling)
                p0 = p1 = np.array([x, y])
                fr, row = rad, [x, y, rad, height]
            else:
                R = rng.uniform(*cfg.ring_major_radius)
                r = rng.uniform(*cfg.ring_tube_radius)
                R = min(R, ceiling / 2 - r - cfg.ring_clearance)
                reach = R + r
                yaw = rng.uniform(-np.pi, np.pi)
                x = rng.uniform(band + reach, W - band - reach)
                y = rng.uniform(band + reach, L - band - reach)
                z = rng.uniform(reach + cfg.ring_clearance, ceiling - reach - cfg.ring_clearance)
                e1 = np.array([-np.sin(yaw), np.cos(yaw)]) * reach
                p0, p1 = np.array([x, y]) - e1, np.array([x, y]) + e1
                fr, row = r, [x, y, z, yaw, R, r]
            if radius.size:
                gap = _segment_distance(p0, p1, seg0, seg1) - radius - fr
                if np.any(gap < cfg.min_gap):
                    continue
            seg0 = np.vstack([seg0, p0])
            seg1 = np.vstack([seg1, p1])
            radius = np.append(radius, fr)
            (columns if kind == "column" else rings).append(row)
            break
    return World(
        columns=np.asarray(columns, dtype=np.float64).reshape(-1, 4),
        rings=np.asarray(rings, dtype=np.float64).reshape(-1, 6),
        size=np.array([W, L, ceiling], dtype=np.float64),
    )
