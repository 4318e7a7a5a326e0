"""Positive time map τ ↔ T (GCOPTER's, C² at τ = 0): forward, backward and gradient.

τ > 0: T = (τ/2 + 1)τ + 1;  τ ≤ 0: T = 1/((τ/2 − 1)τ + 1). Both branches are finite for every
real τ (the second denominator is ≥ 1/2), so array libraries may evaluate both and select
(safe under autograd). One body per map for numpy and torch alike (the array's
:class:`~e2eplan.ops.Ops`: a torch tensor in, a differentiable torch tensor out,
on its device and dtype; anything else is taken as a float64 numpy array); the scalar twins
below serve the numba kernels and are tested equal.
"""

from __future__ import annotations

import numpy as np

from e2eplan.ops import NUMPY_OPS, ops_of
from e2eplan.traj._jit import jitable


def _with_ops(x):
    """x as an array of its library (float64 numpy unless a torch tensor) and that :class:`Ops`."""
    ops = ops_of(x)
    return (np.asarray(x, dtype=float) if ops is NUMPY_OPS else x), ops


def tau_to_T(tau):
    """τ (...,) → T (...,) > 0 (numpy or torch)."""
    tau, ops = _with_ops(tau)
    return ops.where(tau > 0.0, (0.5 * tau + 1.0) * tau + 1.0,
                     1.0 / ((0.5 * tau - 1.0) * tau + 1.0))


def T_to_tau(T):
    """T (...,) > 0 → τ (...,): the inverse of :func:`tau_to_T` (numpy or torch)."""
    T, ops = _with_ops(T)
    up = ops.sqrt(2.0 * ops.clip(T, 1.0, None) - 1.0) - 1.0
    down = 1.0 - ops.sqrt(ops.clip(2.0 / ops.clip(T, None, 1.0) - 1.0, 0.0, None))
    return ops.where(T > 1.0, up, down)


def dT_dtau(tau):
    """τ (...,) → dT/dτ (...,) > 0 (chain rule: ∂J/∂τ = ∂J/∂T · dT/dτ; numpy or torch)."""
    tau, ops = _with_ops(tau)
    den = (0.5 * tau - 1.0) * tau + 1.0
    return ops.where(tau > 0.0, tau + 1.0, (1.0 - tau) / (den * den))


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
