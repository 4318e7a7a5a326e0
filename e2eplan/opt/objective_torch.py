"""The torch entry points of the one corridor objective (:mod:`e2eplan.opt.objective`).

Same formula and same bodies as the numpy reference: the batched functions there take torch
tensors (float32 or float64, on the inputs' device) and stay twice differentiable by autograd
in the decision variables x = (q, τ) and the parameters φ = (centers, half, head, tail). This
module names them as the layer (DESIGN §8), the KKT check and the torch solver call them, and
adds the torch-only dense check of the layer (no gradient, inf where not finite).
"""

from __future__ import annotations

import torch

from e2eplan.ops import Ops, torch_ops
from e2eplan.opt.config import Limits
from e2eplan.opt.objective import (constraint_points_batch as constraint_points,  # noqa: F401
                                   cost_terms_batch as cost_terms, cost_x, dense_terms_batch,
                                   durations, expand_half, join_x, smoothed_l1, split_x,
                                   total_cost_batch as total_cost)

__all__ = ["constraint_points", "cost_terms", "cost_x", "dense_violation", "durations",
           "expand_half", "join_x", "ops", "smoothed_l1", "split_x", "total_cost"]


def ops() -> Ops:
    """The torch :class:`~e2eplan.ops.Ops` (:func:`~e2eplan.ops.torch_ops`)."""
    return torch_ops()


def dense_violation(coeffs: torch.Tensor, T: torch.Tensor, head: torch.Tensor,
                    centers: torch.Tensor, half: torch.Tensor, limits: Limits | None = None,
                    samples: int = 32) -> torch.Tensor:
    """The dense check in torch, on the inputs' device: coeffs (B, N, 6, 3), T (B, N), head
    (B, 3, 3), centers (B, Nλ, 3), half (B, Nλ) or (B, Nλ, 3) → the largest violation (B,)
    ≥ 0 of the cubes and the true limits (:func:`e2eplan.opt.objective.dense_terms_batch`; inf
    where not finite). No gradient."""
    limits = Limits() if limits is None else limits
    with torch.no_grad():
        terms = dense_terms_batch(coeffs, T, head, centers, half, limits, samples)
        worst = torch.stack(list(terms.values()), 0).amax(0)
        finite = torch.isfinite(coeffs).flatten(1).all(1) & torch.isfinite(T).all(1)
        return torch.where(finite & torch.isfinite(worst), worst, torch.full_like(worst, float("inf")))
