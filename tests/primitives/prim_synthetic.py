"""Synthetic experts tables for the primitives tests: smooth arcs in random planning frames."""

from __future__ import annotations

import numpy as np

from e2eplan.expert.io import ExpertTable, write_experts
from e2eplan.frames import planning_to_world


def arc_chains(rng: np.random.Generator, m: int, n_points: int, horizon: float) -> np.ndarray:
    """(m, Nλ, 3) planning-frame chains: constant-curvature turns with a climb, end at 0.4–1.0 D."""
    families = np.array([-0.15, -0.07, 0.0, 0.07, 0.15])
    kappa = families[rng.integers(0, len(families), m)] + rng.normal(0, 0.01, m)
    slope = rng.choice([-0.15, 0.0, 0.15], m) + rng.normal(0, 0.01, m)
    length = horizon * rng.uniform(0.4, 1.0, m)
    s = length[:, None] * np.arange(1, n_points + 1)[None, :] / n_points
    k = kappa[:, None]
    small = np.abs(k) < 1e-9
    safe_k = np.where(small, 1.0, k)
    x = np.where(small, s, np.sin(k * s) / safe_k)
    y = np.where(small, 0.0, (1 - np.cos(k * s)) / safe_k)
    z = slope[:, None] * s
    return np.stack([x, y, z], -1)


def make_table(seed: int, m: int, pieces: int = 4, lam: int = 5, horizon: float = 8.0,
               split_p=(0.7, 0.15, 0.15)) -> ExpertTable:
    """An ExpertTable of m synthetic rows (world frame) with random splits."""
    rng = np.random.default_rng(seed)
    nl = pieces * lam
    chains = arc_chains(rng, m, nl, horizon)
    start = np.column_stack([rng.uniform(0, 50, m), rng.uniform(0, 50, m), rng.uniform(1, 5, m)])
    yaw = rng.uniform(-np.pi, np.pi, m)
    points = planning_to_world(chains, start, yaw)
    start_state = np.zeros((m, 3, 3))
    start_state[:, 0] = start
    return ExpertTable(
        coeffs=np.zeros((m, pieces, 6, 3)), durations=np.ones((m, pieces)), start_state=start_state,
        start_yaw=yaw, goal=points[:, -1].copy(), world=rng.integers(0, 5, m).astype(np.int32),
        split=rng.choice(3, m, p=split_p).astype(np.int8), episode=np.arange(m, dtype=np.int32),
        step=np.zeros(m, np.int32), points=points, box_center=points.copy(), box_half=np.ones((m, nl, 3)),
        energy=np.ones(m), cost=np.ones(m),
    )


def save_table(path, table: ExpertTable, *, pieces: int = 4, lam: int = 5, horizon: float = 8.0):
    write_experts(
        path, table,
        summary={"attempted": len(table), "recorded": len(table), "failures": {}, "episodes": len(table), "episodes_reached": 0},
        attrs={"pieces": pieces, "lam": lam, "limits": {}, "rho": 1.0, "drone_radius": 0.25, "horizon": horizon},
        config={}, inputs={},
    )
    return path
