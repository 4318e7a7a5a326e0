"""The planning frame (DESIGN §2): one source of truth for world ↔ planning transforms.

Planning frame ("body frame" in the paper): origin at the robot's position at planning time,
x along its current yaw heading, z up (gravity aligned, no roll or pitch). Pure numpy.
"""

from __future__ import annotations

import numpy as np

from e2eplan.traj.flatness import GRAVITY


def yaw_rotation(yaw: np.ndarray | float) -> np.ndarray:
    """Rotation R (..., 3, 3) with columns the planning axes in world coordinates: p_world = R p_plan."""
    yaw = np.asarray(yaw, dtype=np.float64)
    c, s = np.cos(yaw), np.sin(yaw)
    zero, one = np.zeros_like(yaw), np.ones_like(yaw)
    return np.stack(
        [np.stack([c, -s, zero], -1), np.stack([s, c, zero], -1), np.stack([zero, zero, one], -1)], -2
    )


def world_to_planning(p_world: np.ndarray, origin_world: np.ndarray, yaw: np.ndarray | float) -> np.ndarray:
    """Points (..., P, 3) in the world → the planning frame at origin (..., 3) with heading yaw (...)."""
    R = yaw_rotation(yaw)
    d = np.asarray(p_world, dtype=np.float64) - np.asarray(origin_world, dtype=np.float64)[..., None, :]
    return np.einsum("...ji,...pj->...pi", R, d)


def planning_to_world(p_plan: np.ndarray, origin_world: np.ndarray, yaw: np.ndarray | float) -> np.ndarray:
    """Inverse of :func:`world_to_planning`: points (..., P, 3) in the planning frame → world."""
    R = yaw_rotation(yaw)
    return np.einsum("...ij,...pj->...pi", R, np.asarray(p_plan, dtype=np.float64)) + np.asarray(origin_world)[..., None, :]


def vectors_world_to_planning(v_world: np.ndarray, yaw: np.ndarray | float) -> np.ndarray:
    """Free vectors (velocity, acceleration) (..., P, 3) in the world → planning frame (rotation only)."""
    R = yaw_rotation(yaw)
    return np.einsum("...ji,...pj->...pi", R, np.asarray(v_world, dtype=np.float64))


def vectors_planning_to_world(v_plan: np.ndarray, yaw: np.ndarray | float) -> np.ndarray:
    """Free vectors (..., P, 3) in the planning frame → world."""
    R = yaw_rotation(yaw)
    return np.einsum("...ij,...pj->...pi", R, np.asarray(v_plan, dtype=np.float64))


def yaw_quaternion(yaw: np.ndarray | float) -> np.ndarray:
    """Quaternion (..., 4) x, y, z, w of the pure yaw rotation (the planning frame in the world)."""
    yaw = np.asarray(yaw, dtype=np.float64)
    zero = np.zeros_like(yaw)
    return np.stack([zero, zero, np.sin(yaw / 2), np.cos(yaw / 2)], -1)


HEADING_MIN_SPEED = 0.3
"""Horizontal speed (m/s) above which :func:`heading_of` follows the velocity."""


def heading_of(velocity_world: np.ndarray, fallback_direction: np.ndarray, min_speed: float = HEADING_MIN_SPEED) -> float:
    """Yaw of the horizontal velocity when faster than ``min_speed``, else of ``fallback_direction``."""
    v = np.asarray(velocity_world, dtype=np.float64)
    if np.hypot(v[0], v[1]) >= min_speed:
        return float(np.arctan2(v[1], v[0]))
    d = np.asarray(fallback_direction, dtype=np.float64)
    return float(np.arctan2(d[1], d[0])) if np.hypot(d[0], d[1]) > 1e-9 else 0.0


def normalise_end_distance(points_plan: np.ndarray, horizon: float, min_end_distance: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
    """Scale each chain of points (..., P, 3) so that its last point lies at distance ``horizon``.

    The direction of every point from the origin is kept (a uniform scaling about the planning
    origin). Returns the scaled points and the scale (...,) = horizon / |p_last|; a chain whose
    end is closer than ``min_end_distance`` is left unscaled (scale 1).
    """
    pts = np.asarray(points_plan, dtype=np.float64)
    end = np.linalg.norm(pts[..., -1, :], axis=-1)
    scale = np.where(end > min_end_distance, horizon / np.maximum(end, min_end_distance), 1.0)
    return pts * scale[..., None, None], scale


def cube_half_in_planning(box_half_world: np.ndarray, yaw: np.ndarray | float) -> np.ndarray:
    """Largest planning-frame-aligned cube half side inside a world-axis box (DESIGN §6).

    box_half_world (..., P, 3), yaw (...) → (..., P): min(hx/(|cos ψ|+|sin ψ|), hy/(|cos ψ|+|sin ψ|), hz).
    """
    h = np.asarray(box_half_world, dtype=np.float64)
    yaw = np.asarray(yaw, dtype=np.float64)
    k = (np.abs(np.cos(yaw)) + np.abs(np.sin(yaw)))[..., None]
    return np.minimum(np.minimum(h[..., 0] / k, h[..., 1] / k), h[..., 2])


def flatness_quaternion(acceleration_world: np.ndarray, yaw: np.ndarray | float, g: float = GRAVITY) -> np.ndarray:
    """Body attitude (..., 4) x, y, z, w from differential flatness: thrust along body z.

    z_b = (a + g e_z)/‖a + g e_z‖; x_b is the heading (cos ψ, sin ψ, 0) projected orthogonal to
    z_b. Falls back to a pure yaw when the thrust vanishes (free fall).
    """
    a = np.asarray(acceleration_world, dtype=np.float64)
    yaw = np.broadcast_to(np.asarray(yaw, dtype=np.float64), a.shape[:-1])
    t = a + np.array([0.0, 0.0, g])
    norm = np.linalg.norm(t, axis=-1, keepdims=True)
    z_b = np.where(norm > 1e-6, t / np.maximum(norm, 1e-12), np.array([0.0, 0.0, 1.0]))
    x_c = np.stack([np.cos(yaw), np.sin(yaw), np.zeros_like(yaw)], -1)
    y_b = np.cross(z_b, x_c)
    y_norm = np.linalg.norm(y_b, axis=-1, keepdims=True)
    y_b = np.where(y_norm > 1e-9, y_b / np.maximum(y_norm, 1e-12), np.stack([-np.sin(yaw), np.cos(yaw), np.zeros_like(yaw)], -1))
    x_b = np.cross(y_b, z_b)
    R = np.stack([x_b, y_b, z_b], -1)  # columns: body axes in the world
    return rotation_to_quaternion(R)


def rotation_to_quaternion(R: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) → unit quaternions (..., 4) x, y, z, w with w >= 0.

    Shepperd's method: the square root is taken of the largest of 1 + trace and 1 + 2·R_ii − trace
    (never of a number near zero), the other three components come from off-diagonal sums or
    differences divided by it; accurate to rounding for every rotation, 180° turns included.
    """
    R = np.asarray(R, dtype=np.float64)
    m00, m11, m22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    d21, d02, d10 = R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]
    s01, s02, s12 = R[..., 0, 1] + R[..., 1, 0], R[..., 0, 2] + R[..., 2, 0], R[..., 1, 2] + R[..., 2, 1]
    # 4·q_k² for k = w, x, y, z; pick the largest per matrix.
    four_sq = np.stack([1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22], -1)
    pick = np.argmax(four_sq, axis=-1)
    r = np.sqrt(np.maximum(np.take_along_axis(four_sq, pick[..., None], -1)[..., 0], 1e-300))  # 2·|q_pick|
    candidates = np.stack(
        [
            np.stack([d21, d02, d10, r * r], -1),  # w largest: (x, y, z, w)·(4w)
            np.stack([r * r, s01, s02, d21], -1),  # x largest
            np.stack([s01, r * r, s12, d02], -1),  # y largest
            np.stack([s02, s12, r * r, d10], -1),  # z largest
        ],
        -2,
    )
    q = np.take_along_axis(candidates, pick[..., None, None], -2)[..., 0, :] / (2.0 * r[..., None])
    q = np.where(q[..., 3:4] < 0, -q, q)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def quaternion_to_rotation(q: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4) x, y, z, w → rotation matrices (..., 3, 3)."""
    q = np.asarray(q, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def planning_yaw(quaternion_xyzw: np.ndarray) -> np.ndarray:
    """Start yaw ψ (S,) of the planning frame from the dataset's flatness attitude (S, 4) x y z w.

    :func:`e2eplan.frames.flatness_quaternion` builds y_b = normalise(z_b × x_c) from the heading
    x_c = (cos ψ, sin ψ, 0), so x_c is the horizontal unit vector orthogonal to y_b:
    ±(y_b,y, −y_b,x, 0), the sign that makes it agree with x_b.
    """
    R = quaternion_to_rotation(np.asarray(quaternion_xyzw, dtype=np.float64))
    x_b, y_b = R[..., :, 0], R[..., :, 1]
    hx, hy = y_b[..., 1], -y_b[..., 0]
    sign = np.where(hx * x_b[..., 0] + hy * x_b[..., 1] >= 0, 1.0, -1.0)
    return np.arctan2(sign * hy, sign * hx)
