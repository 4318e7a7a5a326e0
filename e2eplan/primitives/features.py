"""Planning-frame features of expert trajectories and nearest-primitive labels (DESIGN §5).

:func:`primitive_features` is the one transform from an expert's world-frame constraint points
to the space the primitives live in; the dataset and the model call it too, so labels and
primitives always agree. Pure numpy, float64.
"""

from __future__ import annotations

import numpy as np

from e2eplan.frames import normalise_end_distance, world_to_planning

NORMALISATION = "end_distance"
"""Name of the normalisation stored with the library: uniform scaling so the last point is at D."""

DEFAULT_MIN_END_DISTANCE = 1e-3
"""Chains ending closer than this (m) to their origin are left unscaled."""


def primitive_features(
    points_world: np.ndarray,
    start_position: np.ndarray,
    start_yaw: np.ndarray,
    horizon: float,
    *,
    min_end_distance: float = DEFAULT_MIN_END_DISTANCE,
) -> np.ndarray:
    """Constraint points (M, Nλ, 3) world → planning frame at the start, end distance scaled to D.

    start_position (M, 3) world, start_yaw (M,) rad, horizon D (m). Returns points_plan
    (M, Nλ, 3): origin at the start position, x along the start yaw, z up, every point scaled
    about the origin by D / |p_last| (directions kept), as :func:`e2eplan.frames.normalise_end_distance`.
    """
    points_plan = world_to_planning(points_world, start_position, start_yaw)
    scaled, _ = normalise_end_distance(points_plan, horizon, min_end_distance)
    return scaled


def squared_distances(points_plan: np.ndarray, primitives: np.ndarray, *, chunk_floats: int = 4_000_000) -> np.ndarray:
    """Sum over the Nλ points of squared distances: points (M, Nλ, 3), primitives (K, Nλ, 3) → (M, K).

    Computed from exact differences (no ‖x‖² − 2x·c + ‖c‖² cancellation), in row chunks to bound memory.
    """
    x = np.asarray(points_plan, dtype=np.float64).reshape(len(points_plan), -1)
    c = np.asarray(primitives, dtype=np.float64).reshape(len(primitives), -1)
    if x.shape[1] != c.shape[1]:
        raise ValueError(f"points have {x.shape[1] // 3} points per chain, primitives {c.shape[1] // 3}")
    out = np.empty((x.shape[0], c.shape[0]))
    step = max(1, chunk_floats // max(1, c.size))
    for s in range(0, x.shape[0], step):
        d = x[s : s + step, None, :] - c[None, :, :]
        out[s : s + step] = np.einsum("mkd,mkd->mk", d, d)
    return out


def nearest_primitive(points_plan: np.ndarray, primitives: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Label (M,) int64 of the nearest primitive (ties → lowest index) and the squared distance (M,)."""
    d2 = squared_distances(points_plan, primitives)
    if d2.shape[0] == 0:
        return np.zeros(0, np.int64), np.zeros(0)
    labels = np.argmin(d2, axis=1).astype(np.int64)
    return labels, d2[np.arange(len(labels)), labels]


def rms_distance(squared_distance: np.ndarray, n_points: int) -> np.ndarray:
    """RMS over the Nλ points (m) of a chain's distance to its primitive, from the summed squares."""
    return np.sqrt(np.asarray(squared_distance, dtype=np.float64) / n_points)
