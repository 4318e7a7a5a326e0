"""Verification of an expert trajectory against the exact geometry, its boxes and the limits.

A trajectory passes when, with the tolerances of :class:`~e2eplan.expert.config.RecordExpertsConfig`:

- ``collision``: the exact signed distance (ground and ceiling count) is ≥ drone_radius at
  ``verify_samples`` samples per piece (t = j/S · T_i, j = 0..S) — no tolerance;
- ``outside_boxes``: each constraint point p_j (t = j/λ · T_i) satisfies |p_j − c_j| − h_j ≤ box_tol
  per axis;
- ``limits``: at the same dense samples ‖v‖ ≤ v_max + tol, ‖a‖ ≤ a_max + tol,
  thrust_min − tol ≤ ‖a + g e_z‖ ≤ thrust_max + tol and cos(tilt_max)·‖f‖ − f_z ≤ tol (tol =
  ``limit_tol``, the solver's units);
- ``continuity``: position … snap agree at every joint, and p, v, a at t = 0 and t = ΣT agree with
  the head and the tail, within continuity_tol · (1 + |value|); everything finite.
"""

from __future__ import annotations

import numpy as np

from e2eplan.geometry import World
from e2eplan.opt.config import Limits
from e2eplan.opt.objective import constraint_points, limit_violations  # noqa: F401 (re-exported)
from e2eplan.traj import poly

REASONS = ("continuity", "outside_boxes", "limits", "collision")
"""Verification failure reasons, in the order they are tested."""


def dense_samples(coeffs: np.ndarray, T: np.ndarray, samples: int, deriv: int) -> np.ndarray:
    """(N·(S+1), 3) derivative ``deriv`` at t = (j/S)·T_i, j = 0..S, on every piece."""
    fr = np.arange(samples + 1) / float(samples)
    return poly.sample_pieces(coeffs, T, fr, deriv).reshape(-1, 3)


def continuity_error(coeffs: np.ndarray, T: np.ndarray, head: np.ndarray, tail: np.ndarray) -> float:
    """Largest relative jump |x − y| / (1 + |y|) of position … snap at the joints, and of p, v, a
    between the trajectory's ends and head / tail (3, 3)."""
    coeffs = np.asarray(coeffs, dtype=np.float64)
    T = np.asarray(T, dtype=np.float64)
    worst = 0.0
    N = T.shape[0]
    for k in range(5):
        if N > 1:
            end = np.einsum("ik,ikd->id", poly.basis(T[:-1], k), coeffs[:-1])
            start = np.einsum("k,ikd->id", poly.basis(np.zeros(()), k), coeffs[1:])
            worst = max(worst, float(np.max(np.abs(end - start) / (1.0 + np.abs(start)))))
    for k in range(3):
        p0 = poly.basis(np.zeros(()), k) @ coeffs[0]
        p1 = poly.basis(T[-1], k) @ coeffs[-1]
        worst = max(worst, float(np.max(np.abs(p0 - head[k]) / (1.0 + np.abs(head[k])))))
        worst = max(worst, float(np.max(np.abs(p1 - tail[k]) / (1.0 + np.abs(tail[k])))))
    return worst


def limit_violation(vel: np.ndarray, acc: np.ndarray, limits: Limits) -> float:
    """Largest violation (≥ 0, the solver's units) of the dynamic limits at samples (S, 3)
    (the optimizer's :func:`~e2eplan.opt.objective.limit_violations`)."""
    return max(0.0, max(float(np.max(v)) for v in limit_violations(vel, acc, limits).values()))


def box_violation(points: np.ndarray, box_center: np.ndarray, box_half: np.ndarray) -> float:
    """Largest |p − c| − h (m) over the points (P, 3) and axes; ≤ 0 inside."""
    return float(np.max(np.abs(points - box_center) - box_half))


def verify_trajectory(
    world: World,
    coeffs: np.ndarray,
    T: np.ndarray,
    head: np.ndarray,
    tail: np.ndarray,
    box_center: np.ndarray,
    box_half: np.ndarray,
    limits: Limits,
    *,
    lam: int,
    drone_radius: float,
    samples: int = 64,
    box_tol: float = 0.02,
    limit_tol: float = 0.05,
    continuity_tol: float = 1e-6,
) -> str | None:
    """None when the trajectory passes every check, else the first failed reason of :data:`REASONS`.

    coeffs (N, 6, 3), T (N,), head / tail (3, 3) rows p, v, a; box_center / box_half (Nλ, 3) the
    box of each constraint point (world).
    """
    from e2eplan.geometry.sdf import signed_distance

    coeffs = np.asarray(coeffs, dtype=np.float64)
    T = np.asarray(T, dtype=np.float64)
    if not (np.all(np.isfinite(coeffs)) and np.all(np.isfinite(T)) and np.all(T > 0)):
        return "continuity"
    if continuity_error(coeffs, T, head, tail) > continuity_tol:
        return "continuity"
    points = constraint_points(coeffs, T, lam)
    if points.shape != box_center.shape or box_violation(points, box_center, box_half) > box_tol:
        return "outside_boxes"
    vel = dense_samples(coeffs, T, samples, 1)
    acc = dense_samples(coeffs, T, samples, 2)
    if limit_violation(vel, acc, limits) > limit_tol:
        return "limits"
    pos = dense_samples(coeffs, T, samples, 0)
    if np.min(signed_distance(world, pos, bounds=True)) < drone_radius:
        return "collision"
    return None
