"""Quintic polynomial pieces: monomial bases, evaluation of position…snap, sampling.

Coefficients are ascending in local time: ``coeffs[i, k, :]`` multiplies ``t**k`` on piece i,
t ∈ [0, T_i]. Powers are built by repeated multiplication (never ``t**k``), so the same recipe is
safe under autograd at t = 0 (see :mod:`e2eplan.traj.minco_torch`).
"""

from __future__ import annotations

import numpy as np

from e2eplan.traj._jit import jitable

DEGREE = 5
"""Polynomial degree of a MINCO s = 3 piece."""
NCOEF = DEGREE + 1
"""Coefficients per piece and axis."""
MAX_DERIV = 5
"""Highest derivative with a non-zero basis (order 5: crackle); 0 position … 4 snap."""

FALLING = np.array(
    [[float(np.prod(np.arange(n - k + 1, n + 1))) if n >= k else 0.0 for n in range(NCOEF)]
     for k in range(MAX_DERIV + 2)]
)
"""(7, 6): FALLING[k, n] = n!/(n−k)!, the factor of d^k/dt^k t^n = FALLING[k, n]·t^(n−k)."""


def powers(t: np.ndarray) -> np.ndarray:
    """t: (...,) → (..., 6) the powers [1, t, …, t^5]."""
    t = np.asarray(t, dtype=float)
    out = np.empty(t.shape + (NCOEF,))
    out[..., 0] = 1.0
    for n in range(1, NCOEF):
        out[..., n] = out[..., n - 1] * t
    return out


def basis(t: np.ndarray, deriv: int = 0) -> np.ndarray:
    """t: (...,) → (..., 6) row β with d^deriv/dt^deriv p(t) = β · c (c: (6, 3) one piece)."""
    if not 0 <= deriv <= MAX_DERIV + 1:
        raise ValueError(f"deriv must be in [0, {MAX_DERIV + 1}], got {deriv}")
    pw = powers(t)
    out = np.zeros_like(pw)
    if deriv < NCOEF:
        out[..., deriv:] = pw[..., : NCOEF - deriv] * FALLING[deriv, deriv:]
    return out


def evaluate_local(coeffs: np.ndarray, piece: np.ndarray, t_local: np.ndarray,
                   deriv: int = 0) -> np.ndarray:
    """coeffs (N, 6, 3), piece (...,) int, t_local (...,) → (..., 3) derivative ``deriv``."""
    coeffs = np.asarray(coeffs, dtype=float)
    b = basis(t_local, deriv)
    return np.einsum("...k,...kd->...d", b, coeffs[np.asarray(piece)])


def locate(T: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """T (N,), t (...,) global times → (piece (...,) int, t_local (...,)); clipped to [0, ΣT]."""
    T = np.asarray(T, dtype=float)
    ends = np.cumsum(T)
    t = np.clip(np.asarray(t, dtype=float), 0.0, ends[-1])
    piece = np.minimum(np.searchsorted(ends, t, side="right"), len(T) - 1)
    starts = ends - T
    return piece, t - starts[piece]


def evaluate(coeffs: np.ndarray, T: np.ndarray, t: np.ndarray, deriv: int = 0) -> np.ndarray:
    """coeffs (N, 6, 3), T (N,), global times t (...,) → (..., 3) derivative ``deriv``."""
    piece, tl = locate(T, t)
    return evaluate_local(coeffs, piece, tl, deriv)


def piece_fractions(count: int, include_start: bool = False) -> np.ndarray:
    """(count,) fractions s = j/count, j = 1..count (or 0..count−1): sample times s·T_i."""
    j = np.arange(0, count) if include_start else np.arange(1, count + 1)
    return j / float(count)


def sample_pieces(coeffs: np.ndarray, T: np.ndarray, fractions: np.ndarray,
                  deriv: int = 0) -> np.ndarray:
    """coeffs (N, 6, 3), T (N,), fractions (S,) → (N, S, 3) derivative at t = s·T_i per piece."""
    T = np.asarray(T, dtype=float)
    t_local = T[:, None] * np.asarray(fractions, dtype=float)[None, :]
    return np.einsum("isk,ikd->isd", basis(t_local, deriv), np.asarray(coeffs, dtype=float))


@jitable
def derivs_at(c: np.ndarray, i: int, t: float, out: np.ndarray) -> None:
    """out (4, 3) ← position, velocity, acceleration, jerk of piece i at local time t; c the
    stacked coefficients (6N, 3), row 6i + k ↔ t^k (loop style, Horner; numba-safe)."""
    for d in range(3):
        c0 = c[6 * i, d]
        c1 = c[6 * i + 1, d]
        c2 = c[6 * i + 2, d]
        c3 = c[6 * i + 3, d]
        c4 = c[6 * i + 4, d]
        c5 = c[6 * i + 5, d]
        out[0, d] = c0 + t * (c1 + t * (c2 + t * (c3 + t * (c4 + t * c5))))
        out[1, d] = c1 + t * (2.0 * c2 + t * (3.0 * c3 + t * (4.0 * c4 + t * 5.0 * c5)))
        out[2, d] = 2.0 * c2 + t * (6.0 * c3 + t * (12.0 * c4 + t * 20.0 * c5))
        out[3, d] = 6.0 * c3 + t * (24.0 * c4 + t * 60.0 * c5)


@jitable
def add_basis_row(gc: np.ndarray, i: int, t: float, k: int, w: np.ndarray) -> None:
    """gc[6i + n, :] += β_k(t)[n] · w (3,): the pull-back of a weight on the k-th derivative of
    piece i at local time t onto its coefficients (6N, 3)."""
    tp = 1.0
    for n in range(k, NCOEF):
        f = FALLING[k, n] * tp
        gc[6 * i + n, 0] += f * w[0]
        gc[6 * i + n, 1] += f * w[1]
        gc[6 * i + n, 2] += f * w[2]
        tp *= t
