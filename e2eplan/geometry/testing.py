"""Random worlds for tests and benchmarks (not the ``gen-worlds`` generator)."""

from __future__ import annotations

import numpy as np

from e2eplan.geometry.world import World


def random_world(seed: int, n_columns: int = 100, n_rings: int = 100,
                 size: tuple[float, float, float] = (50.0, 50.0, 6.0)) -> World:
    """A world with uniformly placed columns (radius 0.2-0.8 m, height 2 m-ceiling) and
    upright rings (R 0.5-1.5 m, r 0.05-0.2 m, random yaw), overlaps allowed."""
    rng = np.random.default_rng(seed)
    w, l, h = size
    cols = np.column_stack([rng.uniform(1, w - 1, n_columns), rng.uniform(1, l - 1, n_columns),
                            rng.uniform(0.2, 0.8, n_columns),
                            rng.uniform(min(2.0, h), h, n_columns)])
    major = rng.uniform(0.5, 1.5, n_rings)
    minor = rng.uniform(0.05, 0.2, n_rings)
    zc = rng.uniform(np.minimum(major + minor, h / 2), np.maximum(h - major - minor, h / 2))
    rings = np.column_stack([rng.uniform(1, w - 1, n_rings), rng.uniform(1, l - 1, n_rings), zc,
                             rng.uniform(-np.pi, np.pi, n_rings), major, minor])
    return World(cols, rings, np.array(size, dtype=float))


def uniform_points(rng: np.random.Generator, world: World, n: int, margin: float = 0.5
                   ) -> np.ndarray:
    """n points uniform in the world box grown by ``margin`` on every side: (n, 3)."""
    return rng.uniform(np.full(3, -margin), world.size + margin, (n, 3))
