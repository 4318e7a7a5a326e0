"""Banded LU without pivoting: O(n·p·q) factor, O(n·(p+q)) solves, plain loops.

Storage: ``ab[i, P + j - i]`` holds A[i, j] for −P ≤ j − i ≤ Q, so ``ab`` is (n, P + Q + 1).
The loops are written so that numba compiles them unchanged (the fast path jits these very
functions); run as plain Python they are the readable reference, checked against
``numpy.linalg.solve``. No pivoting: valid for the MINCO row order of :mod:`e2eplan.traj.minco`
(every leading minor is non-singular for T > 0), as in GCOPTER's ``BandedSystem``.
"""

from __future__ import annotations

import numpy as np

from e2eplan.traj._jit import jitable


@jitable
def band_get(ab: np.ndarray, p: int, i: int, j: int) -> float:
    """A[i, j] from band storage (0 outside the band)."""
    k = p + j - i
    if k < 0 or k >= ab.shape[1]:
        return 0.0
    return ab[i, k]


def band_to_dense(ab: np.ndarray, p: int) -> np.ndarray:
    """ab (n, P+Q+1) → dense (n, n)."""
    n, w = ab.shape
    out = np.zeros((n, n))
    for i in range(n):
        for k in range(w):
            j = i + k - p
            if 0 <= j < n:
                out[i, j] = ab[i, k]
    return out


@jitable
def factor(ab: np.ndarray, p: int, q: int) -> None:
    """In place: ab ← its LU factors (unit lower L below the diagonal, U on and above)."""
    n = ab.shape[0]
    for k in range(n - 1):
        i_max = min(k + p, n - 1)
        j_max = min(k + q, n - 1)
        pivot = ab[k, p]
        for i in range(k + 1, i_max + 1):
            lik = ab[i, p + k - i]
            if lik != 0.0:
                lik /= pivot
                ab[i, p + k - i] = lik
                for j in range(k + 1, j_max + 1):
                    ab[i, p + j - i] -= lik * ab[k, p + j - k]


@jitable
def solve(ab: np.ndarray, p: int, q: int, rhs: np.ndarray) -> None:
    """In place: rhs (n, d) ← A⁻¹ rhs, with ab from :func:`factor`."""
    n = ab.shape[0]
    d = rhs.shape[1]
    for j in range(n):
        for i in range(j + 1, min(j + p, n - 1) + 1):
            lij = ab[i, p + j - i]
            if lij != 0.0:
                for c in range(d):
                    rhs[i, c] -= lij * rhs[j, c]
    for j in range(n - 1, -1, -1):
        inv = 1.0 / ab[j, p]
        for c in range(d):
            rhs[j, c] *= inv
        for i in range(max(0, j - q), j):
            uij = ab[i, p + j - i]
            if uij != 0.0:
                for c in range(d):
                    rhs[i, c] -= uij * rhs[j, c]


@jitable
def solve_transposed(ab: np.ndarray, p: int, q: int, rhs: np.ndarray) -> None:
    """In place: rhs (n, d) ← A⁻ᵀ rhs (the adjoint solve), with ab from :func:`factor`."""
    n = ab.shape[0]
    d = rhs.shape[1]
    for j in range(n):  # Uᵀ y = rhs, Uᵀ lower triangular
        inv = 1.0 / ab[j, p]
        for c in range(d):
            rhs[j, c] *= inv
        for i in range(j + 1, min(j + q, n - 1) + 1):
            uji = ab[j, p + i - j]
            if uji != 0.0:
                for c in range(d):
                    rhs[i, c] -= uji * rhs[j, c]
    for j in range(n - 1, -1, -1):  # Lᵀ x = y, Lᵀ unit upper triangular
        for i in range(max(0, j - p), j):
            lji = ab[j, p + i - j]
            if lji != 0.0:
                for c in range(d):
                    rhs[i, c] -= lji * rhs[j, c]
