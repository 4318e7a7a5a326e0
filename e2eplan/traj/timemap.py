"""Positive time map τ ↔ T (GCOPTER's, C² at τ = 0): forward, backward and gradient.

τ > 0: T = (τ/2 + 1)τ + 1;  τ ≤ 0: T = 1/((τ/2 − 1)τ + 1). Both branches are finite for every
real τ (the second denominator is ≥ 1/2), so array libraries may evaluate both and select.
"""

from __future__ import annotations

import numpy as np

from e2eplan.traj._jit import jitable


def tau_to_T(tau: np.ndarray) -> np.ndarray:
    """τ (...,) → T (...,) > 0."""
    tau = np.asarray(tau, dtype=float)
    return np.where(tau > 0.0, (0.5 * tau + 1.0) * tau + 1.0,
                    1.0 / ((0.5 * tau - 1.0) * tau + 1.0))


def T_to_tau(T: np.ndarray) -> np.ndarray:
    """T (...,) > 0 → τ (...,): the inverse of :func:`tau_to_T`."""
    T = np.asarray(T, dtype=float)
    up = np.sqrt(2.0 * np.maximum(T, 1.0) - 1.0) - 1.0
    down = 1.0 - np.sqrt(np.maximum(2.0 / np.minimum(T, 1.0) - 1.0, 0.0))
    return np.where(T > 1.0, up, down)


def dT_dtau(tau: np.ndarray) -> np.ndarray:
    """τ (...,) → dT/dτ (...,) > 0 (chain rule: ∂J/∂τ = ∂J/∂T · dT/dτ)."""
    tau = np.asarray(tau, dtype=float)
    den = (0.5 * tau - 1.0) * tau + 1.0
    return np.where(tau > 0.0, tau + 1.0, (1.0 - tau) / (den * den))


@jitable
def tau_to_T_scalar(tau: float) -> float:
    """Scalar :func:`tau_to_T` for loop-style (numba) code."""
    if tau > 0.0:
        return (0.5 * tau + 1.0) * tau + 1.0
    return 1.0 / ((0.5 * tau - 1.0) * tau + 1.0)


@jitable
def dT_dtau_scalar(tau: float) -> float:
    """Scalar :func:`dT_dtau` for loop-style (numba) code."""
    if tau > 0.0:
        return tau + 1.0
    den = (0.5 * tau - 1.0) * tau + 1.0
    return (1.0 - tau) / (den * den)


@jitable
def T_to_tau_scalar(T: float) -> float:
    """Scalar :func:`T_to_tau` (T > 0) for loop-style (numba) code."""
    if T > 1.0:
        return np.sqrt(2.0 * T - 1.0) - 1.0
    return 1.0 - np.sqrt(max(2.0 / T - 1.0, 0.0))
