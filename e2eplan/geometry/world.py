"""The obstacle description of one world (DESIGN §3): columns, rings, ground and ceiling.

World frame: x east, y north, z up (metres). The ground is the plane z = 0 and the ceiling
the plane z = size[2]; both count as obstacles for clearance and box tests.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class World:
    """Obstacles of one world.

    columns: (n, 4) float64 rows x, y, radius, height; vertical cylinders standing on z = 0.
    rings:   (m, 6) float64 rows x, y, z (centre), yaw, major radius R, tube radius r.
             The ring's axis is (cos yaw, sin yaw, 0); the ring lies in the vertical plane
             normal to that axis.
    size:    (3,) float64 W (x extent), L (y extent), ceiling height; the area is
             [0, W] x [0, L] x [0, ceiling].
    """

    columns: np.ndarray
    rings: np.ndarray
    size: np.ndarray

    def __post_init__(self) -> None:
        cols = np.asarray(self.columns, dtype=np.float64).reshape(-1, 4)
        rings = np.asarray(self.rings, dtype=np.float64).reshape(-1, 6)
        size = np.asarray(self.size, dtype=np.float64).reshape(3)
        object.__setattr__(self, "columns", cols)
        object.__setattr__(self, "rings", rings)
        object.__setattr__(self, "size", size)

    @property
    def ceiling(self) -> float:
        return float(self.size[2])

    @property
    def n_obstacles(self) -> int:
        return int(self.columns.shape[0] + self.rings.shape[0])


def least_over_bounds_and_columns(world: World, bounds: bool, of_bounds, of_columns, a: np.ndarray,
                                  b: np.ndarray) -> np.ndarray:
    """(n,) the least of ``of_bounds(world.ceiling, a, b)`` (n,) when ``bounds`` (the ground and the
    ceiling) and of ``of_columns(world.columns, a, b)`` (n, C) over the columns; +inf where there is
    neither. The first step of a box clearance and of a ray cast (a, b: centres and half extents,
    or origins and directions, (n, 3)); the rings follow with their own bound."""
    best = np.full(a.shape[0], np.inf)
    if bounds:
        best = np.minimum(best, of_bounds(world.ceiling, a, b))
    if world.columns.shape[0]:
        best = np.minimum(best, of_columns(world.columns, a, b).min(axis=1))
    return best


def ring_frames(rings: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centre, unit axis and two in-plane unit vectors of each ring.

    rings: (m, 6). Returns centre (m, 3), axis (m, 3) = (cos yaw, sin yaw, 0), and
    in-plane basis (m, 2, 3): e1 = (-sin yaw, cos yaw, 0) (horizontal), e2 = (0, 0, 1).
    """
    rings = np.asarray(rings, dtype=np.float64).reshape(-1, 6)
    yaw = rings[:, 3]
    c, s = np.cos(yaw), np.sin(yaw)
    zero, one = np.zeros_like(yaw), np.ones_like(yaw)
    axis = np.stack([c, s, zero], axis=-1)
    e1 = np.stack([-s, c, zero], axis=-1)
    e2 = np.stack([zero, zero, one], axis=-1)
    return rings[:, :3].copy(), axis, np.stack([e1, e2], axis=1)
