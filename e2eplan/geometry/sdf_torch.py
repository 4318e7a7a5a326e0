"""Differentiable world signed distance in torch, for the training safety loss.

Same formulas as the numpy reference (``formulas.py``) with a safe square root: below
``SQRT_FLOOR`` its argument is clamped, so the value differs from the exact one by at most
``sqrt(SQRT_FLOOR)`` = 1e-12 m and the gradient is zero instead of NaN on a column's axis, at a
ring's centre or on its tube-centre circle. Brute force over (padded) obstacles: memory is
B x P x (n + m) elements.
"""

from __future__ import annotations

import dataclasses
from typing import Sequence

import numpy as np
import torch

from e2eplan.geometry.checks import GeometryError
from e2eplan.geometry.formulas import column_sd, ring_local, torch_ops, torus_sd
from e2eplan.geometry.world import World

SQRT_FLOOR = 1e-24


def safe_sqrt(x: torch.Tensor) -> torch.Tensor:
    """sqrt(max(x, SQRT_FLOOR)): finite gradient everywhere (zero below the floor)."""
    return torch.sqrt(torch.clamp(x, min=SQRT_FLOOR))


TORCH_OPS = dataclasses.replace(torch_ops(), sqrt=safe_sqrt,
                                relu=lambda x: torch.clamp(x, min=0.0))
"""The torch :class:`~e2eplan.ops.Ops` of the distances: a safe square root and a
relu by ``clamp`` (its gradient at 0 is 1, torch.relu's is 0: kept as the losses were trained)."""


def _check_last(t: torch.Tensor, k: int, name: str) -> None:
    if t.shape[-1] != k:
        raise GeometryError(f"{name}: expected last dimension {k}, got shape {tuple(t.shape)}")


def _masked_min(d: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
    """Min over the last axis of d (..., K) where mask (..., K) is True; +inf if none."""
    if mask is not None:
        d = torch.where(mask, d, torch.full_like(d, float("inf")))
    if d.shape[-1] == 0:
        return torch.full(d.shape[:-1], float("inf"), dtype=d.dtype, device=d.device)
    return d.min(dim=-1).values


def _world_sd(columns, col_mask, rings, ring_mask, ceiling, p, bounds: bool) -> torch.Tensor:
    """columns (B, n, 4), rings (B, m, 6), masks (B, n) / (B, m) or None, ceiling (B,),
    p (B, P, 3) -> (B, P)."""
    px, py, pz = p[..., 0:1], p[..., 1:2], p[..., 2:3]  # (B, P, 1)
    c = columns[:, None, :, :]  # (B, 1, n, 4)
    d_col = column_sd(px - c[..., 0], py - c[..., 1], pz, c[..., 2], c[..., 3], TORCH_OPS)
    r = rings[:, None, :, :]
    a, u, v = ring_local(px - r[..., 0], py - r[..., 1], pz - r[..., 2],
                         torch.cos(r[..., 3]), torch.sin(r[..., 3]))
    d_ring = torus_sd(a, u, v, r[..., 4], r[..., 5], TORCH_OPS)
    best = torch.minimum(
        _masked_min(d_col, None if col_mask is None else col_mask[:, None, :]),
        _masked_min(d_ring, None if ring_mask is None else ring_mask[:, None, :]))
    if bounds:
        z = p[..., 2]
        best = torch.minimum(best, torch.minimum(z, ceiling[:, None] - z))
    return best


def signed_distance_torch(columns: torch.Tensor, rings: torch.Tensor, size: torch.Tensor,
                          p: torch.Tensor, bounds: bool = True) -> torch.Tensor:
    """World signed distance of p (..., 3) -> (...), differentiable with respect to p and the
    obstacle parameters. columns (n, 4), rings (m, 6), size (3,) as in :class:`World`; they are
    cast to p's dtype and device. ``bounds`` counts ground and ceiling. +inf with no obstacle."""
    p = torch.as_tensor(p)
    _check_last(p, 3, "p")
    kw = dict(dtype=p.dtype, device=p.device)
    cols = torch.as_tensor(columns, **kw).reshape(-1, 4)
    rgs = torch.as_tensor(rings, **kw).reshape(-1, 6)
    size = torch.as_tensor(size, **kw).reshape(3)
    flat = p.reshape(1, -1, 3)
    d = _world_sd(cols[None], None, rgs[None], None, size[2:3], flat, bounds)
    return d.reshape(p.shape[:-1])


def signed_distance_torch_batched(columns: torch.Tensor, col_mask: torch.Tensor,
                                  rings: torch.Tensor, ring_mask: torch.Tensor,
                                  size: torch.Tensor, p: torch.Tensor, bounds: bool = True
                                  ) -> torch.Tensor:
    """Signed distances for a batch of samples, each in its own world.

    columns (B, n, 4) and rings (B, m, 6) padded, col_mask (B, n) / ring_mask (B, m) bool
    (True = real obstacle), size (B, 3), p (B, P, 3) -> (B, P). Padded rows are ignored
    (their gradient is zero); build the tensors with :func:`pad_worlds`.
    """
    p = torch.as_tensor(p)
    _check_last(p, 3, "p")
    if p.ndim != 3:
        raise GeometryError(f"p: expected shape (B, P, 3), got {tuple(p.shape)}")
    b = p.shape[0]
    kw = dict(dtype=p.dtype, device=p.device)
    cols = torch.as_tensor(columns, **kw)
    rgs = torch.as_tensor(rings, **kw)
    size = torch.as_tensor(size, **kw)
    cm = torch.as_tensor(col_mask, dtype=torch.bool, device=p.device)
    rm = torch.as_tensor(ring_mask, dtype=torch.bool, device=p.device)
    shapes_ok = (cols.ndim == 3 and cols.shape[0] == b and cols.shape[2] == 4
                 and rgs.ndim == 3 and rgs.shape[0] == b and rgs.shape[2] == 6
                 and tuple(cm.shape) == tuple(cols.shape[:2])
                 and tuple(rm.shape) == tuple(rgs.shape[:2]) and tuple(size.shape) == (b, 3))
    if not shapes_ok:
        raise GeometryError(
            "expected columns (B, n, 4), col_mask (B, n), rings (B, m, 6), ring_mask (B, m), "
            f"size (B, 3) with B = {b}; got {tuple(cols.shape)}, {tuple(cm.shape)}, "
            f"{tuple(rgs.shape)}, {tuple(rm.shape)}, {tuple(size.shape)}")
    return _world_sd(cols, cm, rgs, rm, size[:, 2], p, bounds)


def pad_worlds(worlds: Sequence[World], *, dtype: torch.dtype = torch.float32,
               device: torch.device | str | None = None
               ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Padded obstacle tensors of several worlds for :func:`signed_distance_torch_batched`:
    columns (B, n_max, 4), col_mask (B, n_max), rings (B, m_max, 6), ring_mask (B, m_max),
    size (B, 3). Padding rows are a unit column / ring far from everything, masked out."""
    b = len(worlds)
    n = max([w.columns.shape[0] for w in worlds], default=0)
    m = max([w.rings.shape[0] for w in worlds], default=0)
    cols = np.zeros((b, n, 4))
    cols[..., 2:] = 1.0
    rgs = np.zeros((b, m, 6))
    rgs[..., 4] = 1.0
    rgs[..., 5] = 0.1
    cm = np.zeros((b, n), dtype=bool)
    rm = np.zeros((b, m), dtype=bool)
    size = np.zeros((b, 3))
    for i, w in enumerate(worlds):
        k, j = w.columns.shape[0], w.rings.shape[0]
        cols[i, :k], cm[i, :k] = w.columns, True
        rgs[i, :j], rm[i, :j] = w.rings, True
        size[i] = w.size
    kw = dict(dtype=dtype, device=device)
    return (torch.as_tensor(cols, **kw), torch.as_tensor(cm, device=device),
            torch.as_tensor(rgs, **kw), torch.as_tensor(rm, device=device),
            torch.as_tensor(size, **kw))
