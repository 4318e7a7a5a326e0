"""Where the depth gate (:mod:`e2eplan.model.gate`) looks: the optical frame of the camera that
took an image, and the sample grid along k trajectories (numpy; the compiled twins are in
:mod:`e2eplan.model._gate_kernels`). Re-exported by the gate."""

from __future__ import annotations

import numpy as np

from e2eplan.frames import quaternion_to_rotation, yaw_rotation
from e2eplan.render.camera import R_BODY_OPTICAL, check_pose
from e2eplan.traj import poly

MAX_SAMPLES = 10_000_000
"""Largest k·S a check may sample (refused above: a dt far too small for the durations)."""


def optical_from_world(position_world: np.ndarray, quaternion_xyzw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Camera pose (body position (3,), attitude (4,) x y z w) → (R (3, 3), t (3,)) with
    p_optical = R @ p_world + t (camera at the body origin, DESIGN §2)."""
    p, q = check_pose(position_world, quaternion_xyzw)
    optical_in_world = quaternion_to_rotation(q) @ R_BODY_OPTICAL  # columns: optical axes in the world
    R = optical_in_world.T
    return R, -R @ p


def optical_from_planning(capture_position_world: np.ndarray, capture_quaternion_xyzw: np.ndarray,
                          frame_position_world: np.ndarray, frame_yaw: float) -> tuple[np.ndarray, np.ndarray]:
    """(R, t) with p_optical = R @ p_plan + t: the planning frame (origin (3,), yaw) into the optical
    frame of a camera at the capture pose (position (3,), attitude (4,) x y z w)."""
    o, _ = check_pose(frame_position_world, np.array([0.0, 0.0, 0.0, 1.0]))
    yaw = float(frame_yaw)
    if not np.isfinite(yaw):
        raise ValueError(f"frame_yaw must be finite, got {frame_yaw}")
    R_w, t_w = optical_from_world(capture_position_world, capture_quaternion_xyzw)
    return R_w @ yaw_rotation(yaw), R_w @ o + t_w


def sample_times(durations: np.ndarray, t_from: float, dt: float, horizon: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """durations (k, N) → (times (k, S), start (k,), end (k,)): times min(start + j dt, end),
    j = 0..S−1, so every row holds its grid and its end (repeated where shorter than the longest)."""
    total = durations.sum(axis=1)
    start = np.minimum(t_from, total)
    end = total if horizon <= 0.0 else np.minimum(total, start + horizon)
    steps = max(float(np.ceil((end - start) / dt - 1e-9).max(initial=0.0)), 0.0)  # grid steps to reach the end
    if durations.shape[0] * (steps + 1.0) > MAX_SAMPLES:
        raise ValueError(_too_many(dt, durations.shape[0] * (steps + 1.0)))
    S = int(steps) + 1
    times = np.minimum(start[:, None] + dt * np.arange(S)[None, :], end[:, None])
    return times, start, end


def _too_many(dt: float, n: float) -> str:
    return f"gate dt = {dt} s asks for {n:.0f} samples (limit {MAX_SAMPLES})"


def sample_positions(coeffs: np.ndarray, durations: np.ndarray, times: np.ndarray) -> np.ndarray:
    """coeffs (k, N, 6, 3), durations (k, N), times (k, S) in [0, ΣT] → positions (k, S, 3)."""
    return np.moveaxis(_positions(coeffs, durations, times), 0, -1)


def _positions(coeffs: np.ndarray, durations: np.ndarray, times: np.ndarray) -> np.ndarray:
    """:func:`sample_positions` axis first, (3, k, S): every candidate at once, the power basis of
    :func:`e2eplan.traj.poly.powers` against each sample's piece (no loop over candidates)."""
    k, N = durations.shape
    ends = np.cumsum(durations, axis=1)
    piece = np.repeat(N * np.arange(k)[:, None], times.shape[1], axis=1)  # flat piece index: searchsorted
    for j in range(N - 1):  # 'right' over the inner piece ends
        piece += times >= ends[:, j : j + 1]
    flat = piece.reshape(-1)
    t_local = times.reshape(-1) - np.take((ends - durations).reshape(-1), flat)
    basis = poly.powers(t_local).T  # (6, k S)
    c = np.take(np.ascontiguousarray(coeffs.reshape(k * N, 3 * poly.NCOEF).T), flat, axis=1).reshape(poly.NCOEF, 3, -1)
    p = c[0] * basis[0]
    for n in range(1, poly.NCOEF):
        p += c[n] * basis[n]
    return p.reshape((3,) + times.shape)
