"""Differential flatness of a quadrotor for the limits: acceleration → thrust and tilt.

Mass-normalised thrust vector f = a + g·e_z (world z up); its norm is the collective thrust per
unit mass, and the tilt is the angle between the body z axis (along f) and world z.
"""

from __future__ import annotations

import numpy as np

GRAVITY = 9.81
"""Gravity acceleration g, m/s², along −z in the world frame (the project's one constant)."""


def thrust_vector(acc: np.ndarray, g: float = GRAVITY) -> np.ndarray:
    """acc (..., 3) world → f (..., 3) = a + g e_z, m/s²."""
    f = np.array(acc, dtype=float, copy=True)
    f[..., 2] += g
    return f


def thrust(acc: np.ndarray, g: float = GRAVITY) -> np.ndarray:
    """acc (..., 3) → ‖a + g e_z‖ (...,), m/s²."""
    return np.linalg.norm(thrust_vector(acc, g), axis=-1)


def tilt(acc: np.ndarray, g: float = GRAVITY) -> np.ndarray:
    """acc (..., 3) → tilt angle (...,), rad, in [0, π]; 0 for a zero thrust vector."""
    f = thrust_vector(acc, g)
    n = np.linalg.norm(f, axis=-1)
    cos = np.where(n > 0.0, f[..., 2] / np.where(n > 0.0, n, 1.0), 1.0)
    return np.arccos(np.clip(cos, -1.0, 1.0))


def body_z(acc: np.ndarray, g: float = GRAVITY) -> np.ndarray:
    """acc (..., 3) → unit body z axis (..., 3) along the thrust (e_z where the thrust is 0)."""
    f = thrust_vector(acc, g)
    n = np.linalg.norm(f, axis=-1, keepdims=True)
    ez = np.zeros_like(f)
    ez[..., 2] = 1.0
    return np.where(n > 0.0, f / np.where(n > 0.0, n, 1.0), ez)
