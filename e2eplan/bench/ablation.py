"""The ablation (paper Table 1) on the test split: both models plan every test sample.

Each model plans the way it flies (:class:`~e2eplan.model.planner.LearnedPlanner`, ``top_k``
corridors optimised in one batch, the lowest-cost feasible one chosen; the two models differ in
training only). Per sample: the chosen cubes, the optimised trajectory, ``converged`` (the
planner's ``ok``), ``safe`` (all Nλ cubes valid — finite, half side at least the network's floor
``h_min``, so a broken network's degenerate cubes never count — and clear of the obstacles inflated
by the drone radius: :func:`e2eplan.geometry.boxes.boxes_intersect`, exact for columns and the
bounds, conservative by ≤ 1 mm for rings) and the energy ∫‖jerk‖² dt. The table (:func:`e2eplan.bench.metrics.ablation_metrics`)
is computed from the written file alone.
"""

from __future__ import annotations

import numpy as np

from e2eplan.bench.io import ModelPredictions, Predictions, present_models
from e2eplan.geometry import World
from e2eplan.geometry.boxes import boxes_intersect


def split_test_rows(split: np.ndarray, max_samples: int) -> np.ndarray:
    """Rows of the test split (code 2), at most ``max_samples`` evenly spaced (0: all)."""
    from e2eplan.expert.io import SPLIT_CODES

    rows = np.flatnonzero(np.asarray(split) == SPLIT_CODES["test"])
    if max_samples and rows.size > max_samples:
        rows = rows[np.unique(np.linspace(0, rows.size - 1, max_samples).round().astype(np.int64))]
    return rows


HALF_RTOL = 1e-6
"""Relative slack of the half-side floor (the network's float32 h_min + … rounds to it)."""


def cubes_valid(centers_plan: np.ndarray, half: np.ndarray, h_min: float) -> bool:
    """Whether the cubes (centres (Nλ, 3), half sides (Nλ,)) are ones the network can output: all
    finite, every half side ≥ ``h_min`` (the corridor head's floor)."""
    c, h = np.asarray(centers_plan, dtype=np.float64), np.asarray(half, dtype=np.float64)
    return bool(c.size and h.size and np.all(np.isfinite(c)) and np.all(np.isfinite(h))
                and np.all(h >= float(h_min) * (1.0 - HALF_RTOL)))


def cubes_safe(world: World, position: np.ndarray, yaw: float, centers_plan: np.ndarray, half: np.ndarray,
               drone_radius: float, h_min: float = 0.0) -> bool:
    """Whether every cube (Nλ,) — centres (Nλ, 3) planning frame at (position, yaw), half sides (Nλ,),
    axis-aligned in the planning frame — is valid (:func:`cubes_valid` with the floor ``h_min``) and
    keeps clear of every obstacle inflated by ``drone_radius`` (ground and ceiling included). The
    cubes are tested in the local obstacle frame (the world's obstacles rotated by −yaw about the
    frame's origin), where they are axis-aligned."""
    from e2eplan.train.data import local_obstacles

    if not cubes_valid(centers_plan, half, h_min):
        return False
    local = local_obstacles(world, position, float(yaw), np.inf)
    c = np.asarray(centers_plan, dtype=np.float64).copy()
    c[:, 2] += float(position[2])
    return not bool(boxes_intersect(local, c, np.asarray(half, dtype=np.float64), inflate=drone_radius).any())


def predict(planner, depth_m: np.ndarray, velocity: np.ndarray, acceleration: np.ndarray, goal: np.ndarray,
            worlds: list[World], world_index: np.ndarray, position: np.ndarray, yaw: np.ndarray,
            drone_radius: float) -> ModelPredictions:
    """One model over S samples: depth (S, H, W) m; velocity, acceleration, goal (S, 3) planning frame."""
    S = depth_m.shape[0]
    N, n_pts = planner.pieces, planner.net.arch.n_points
    h_min = float(planner.net.arch.network.h_min)
    out = ModelPredictions(cube_center=np.zeros((S, n_pts, 3)), cube_half=np.zeros((S, n_pts)),
                           coeffs=np.zeros((S, N, 6, 3)), durations=np.zeros((S, N)), converged=np.zeros(S, bool),
                           safe=np.zeros(S, bool), energy=np.full(S, np.nan), objective=np.full(S, np.nan),
                           primitive=np.full(S, -1, np.int64))
    for s in range(S):
        res = planner.plan(depth_m[s], velocity[s], acceleration[s], goal[s])
        out.cube_center[s], out.cube_half[s] = res.cube_center, res.cube_half
        out.coeffs[s], out.durations[s] = res.coeffs, res.durations
        out.converged[s] = bool(res.ok)
        out.primitive[s] = int(res.primitive)
        if res.ok:
            out.energy[s] = float(res.energy)
            out.objective[s] = float(res.energy) + planner.rho * float(np.sum(res.durations))
        out.safe[s] = cubes_safe(worlds[int(world_index[s])], position[s], float(yaw[s]), res.cube_center, res.cube_half,
                                 drone_radius, h_min)
    return out


def ablation_predictions(planners: dict, data, rows: np.ndarray, worlds: list[World], drone_radius: float, top_k: int) -> Predictions:
    """``planners``: 'imitation' and 'joint' → LearnedPlanner; ``data`` the dataset (DepthDataset with images)."""
    from e2eplan.train.data import planning_yaw

    depth = data.depth_m(rows) if rows.size else np.zeros((0, data.camera.height, data.camera.width), np.float32)
    position = data.position[rows].astype(np.float64)
    yaw = planning_yaw(data.quaternion[rows]) if rows.size else np.zeros(0)
    models = {m: predict(planners[m], depth, data.velocity[rows], data.acceleration[rows], data.goal[rows], worlds,
                         data.world[rows], position, yaw, drone_radius) for m in present_models(planners)}
    return Predictions(sample=rows.astype(np.int64), world=data.world[rows].astype(np.int64), position=position,
                       yaw=np.asarray(yaw, dtype=np.float64), label_primitive=data.label_primitive[rows].astype(np.int64),
                       models=models, drone_radius=float(drone_radius), rho=float(planners["joint"].rho), top_k=int(top_k))
