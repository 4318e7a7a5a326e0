"""Batched torch MINCO (s = 3): the same system as :mod:`e2eplan.traj.minco`, for B problems.

Differentiable (twice) by autograd in q, T, head and tail; float32 or float64; on whatever
device the inputs live. A(T) is assembled dense (B, 6N, 6N) from the band layout of the numpy
reference and solved with ``torch.linalg.solve``: for the N ≤ ~10 pieces of this project a
batched dense LU is a handful of kernels, where a banded elimination would be 6N small ones.
"""

from __future__ import annotations

import contextlib
from functools import lru_cache

import numpy as np
import torch

from e2eplan.traj import minco
from e2eplan.traj.poly import FALLING, MAX_DERIV, NCOEF


def powers(t: torch.Tensor) -> torch.Tensor:
    """t (...,) → (..., 6) [1, t, …, t^5] by repeated multiplication (autograd-safe at 0)."""
    out = [torch.ones_like(t)]
    for _ in range(NCOEF - 1):
        out.append(out[-1] * t)
    return torch.stack(out, dim=-1)


def basis(t: torch.Tensor, deriv: int = 0) -> torch.Tensor:
    """t (...,) → (..., 6) row β_deriv(t) (see :func:`e2eplan.traj.poly.basis`)."""
    pw = powers(t)
    fall = torch.as_tensor(FALLING[deriv], dtype=t.dtype, device=t.device)
    idx = torch.as_tensor(np.maximum(np.arange(NCOEF) - deriv, 0), device=t.device)
    return pw[..., idx] * fall


def all_bases(t: torch.Tensor) -> torch.Tensor:
    """t (...,) → (..., 7, 6): β_k(t) for k = 0 … 6."""
    return torch.stack([basis(t, k) for k in range(MAX_DERIV + 2)], dim=-2)


@lru_cache(maxsize=32)
def _layout(n_pieces: int):
    """Index arrays of A(T) for N pieces: T-dependent entries (row, col, piece, k, n) and
    constant entries (row, col, value), read off the numpy reference's row order."""
    dep, const = [], [(0, 0, 1.0), (1, 1, 1.0), (2, 2, 2.0)]
    for i in range(n_pieces - 1):
        for r in range(6):
            k, factor, nxt = minco.JOINT_ROWS[r]
            ri = 6 * i + 3 + r
            dep += [(ri, 6 * i + n, i, int(k), n) for n in range(NCOEF)]
            if nxt >= 0:
                const.append((ri, 6 * (i + 1) + int(nxt), float(factor)))
    last = n_pieces - 1
    for k in range(3):
        dep += [(6 * n_pieces - 3 + k, 6 * last + n, last, k, n) for n in range(NCOEF)]
    return np.array(dep, dtype=np.int64).T, np.array(const).T


_OUTSIDE_TRANSFORMS = getattr(torch._C, "_DisableFuncTorch", contextlib.nullcontext)
"""A context in which tensors are made as if no ``torch.func`` transform were running."""


def _selection(n_pieces: int, dtype: torch.dtype, device: str):
    """Constant tensors placing the T-dependent entries: (gather indices piece, k, n), the
    0/1 selection S (nnz, (6N)²) and the constant part (6N)² of A, flattened; cached.

    Made outside any ``torch.func`` transform: a cached tensor first made inside one (say
    ``torch.func.hessian``) belongs to that transform's level, and a later transform that
    meets it fails with "INTERNAL ASSERT FAILED … escaped?" (torch 2.13)."""
    with _OUTSIDE_TRANSFORMS():
        return _selection_cached(n_pieces, dtype, device)


@lru_cache(maxsize=32)
def _selection_cached(n_pieces: int, dtype: torch.dtype, device: str):
    (rows, cols, piece, k, n), (crow, ccol, cval) = _layout(n_pieces)
    size = 6 * n_pieces
    sel = np.zeros((rows.shape[0], size * size))
    sel[np.arange(rows.shape[0]), rows * size + cols] = 1.0
    const = np.zeros(size * size)
    const[crow.astype(np.int64) * size + ccol.astype(np.int64)] = cval
    dev = torch.device(device)
    idx = tuple(torch.as_tensor(a, device=dev) for a in (piece, k, n))
    return (idx, torch.as_tensor(sel, dtype=dtype, device=dev),
            torch.as_tensor(const, dtype=dtype, device=dev))


def system_matrix(T: torch.Tensor) -> torch.Tensor:
    """T (B, N) → dense A(T) (B, 6N, 6N). Built out of place (a product with a constant 0/1
    selection), so it works under ``torch.func`` transforms (vmap, jacfwd, hessian)."""
    n_pieces = T.shape[-1]
    (piece, k, n), sel, const = _selection(n_pieces, T.dtype, str(T.device))
    vals = all_bases(T)[:, piece, k, n]  # (B, nnz)
    return (vals @ sel + const).reshape(T.shape[0], 6 * n_pieces, 6 * n_pieces)


def rhs(head: torch.Tensor, tail: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
    """head, tail (B, 3, 3), q (B, N−1, 3) → b (B, 6N, 3)."""
    n_pieces = q.shape[1] + 1
    zeros = torch.zeros(q.shape[0], n_pieces - 1, 5, 3, dtype=q.dtype, device=q.device)
    mid = torch.cat([zeros[:, :, :2], q[:, :, None, :], zeros[:, :, 2:]], dim=2)
    return torch.cat([head, mid.reshape(q.shape[0], -1, 3), tail], dim=1)


def coefficients(head: torch.Tensor, tail: torch.Tensor, q: torch.Tensor,
                 T: torch.Tensor) -> torch.Tensor:
    """head, tail (B, 3, 3); q (B, N−1, 3); T (B, N) → coeffs (B, N, 6, 3). A singular or
    overflowing system (absurd T) gives non-finite rows instead of raising, for callers
    (line searches) that reject them."""
    c = torch.linalg.solve_ex(system_matrix(T), rhs(head, tail, q), check_errors=False)[0]
    return c.reshape(T.shape[0], T.shape[1], NCOEF, 3)


def energy(coeffs: torch.Tensor, T: torch.Tensor) -> torch.Tensor:
    """coeffs (B, N, 6, 3), T (B, N) → (B,) ∫‖jerk‖² dt (same formula as the numpy one)."""
    c3, c4, c5 = coeffs[..., 3, :], coeffs[..., 4, :], coeffs[..., 5, :]
    t1 = T[..., None]
    t2 = t1 * t1
    t3 = t2 * t1
    e = (36.0 * c3 * c3 * t1 + 144.0 * c3 * c4 * t2 + 192.0 * c4 * c4 * t3
         + 240.0 * c3 * c5 * t3 + 720.0 * c4 * c5 * t3 * t1 + 720.0 * c5 * c5 * t3 * t2)
    return e.sum(dim=(-1, -2))


def sample_pieces(coeffs: torch.Tensor, T: torch.Tensor, fractions: torch.Tensor,
                  deriv: int) -> torch.Tensor:
    """coeffs (B, N, 6, 3), T (B, N), fractions (S,) → (B, N, S, 3) at t = s·T_i."""
    return torch.einsum("bnsk,bnkd->bnsd", basis(T[..., None] * fractions, deriv), coeffs)
