"""Implicit differentiation of a batched unconstrained minimiser (DESIGN §8).

At a minimiser x*(φ) of J(x, φ), ∇ₓJ(x*, φ) = 0, so dx*/dφ = −(∇²ₓₓJ)⁻¹ ∇²ₓφ J. Autograd gives
exactly this from the expression

    x_out = x* − stopgrad(H + εI)⁻¹ · ∇ₓJ(x*, φ)

whose value is x* (up to one Newton step, which is a polish) and whose derivative in φ is the
implicit one. Only ∇ₓJ is differentiated once more (a mixed second derivative), never the
iterations that found x*, so memory and time do not grow with the iteration count.

Batched: x is (B, D), the objective f(x, *params) returns J (B,), rows independent (the
contract of :mod:`e2eplan.opt.newton_torch`, whose loop finds x* and whose Hessian H is used
here, with the same positive-definite shift rule).
"""

from __future__ import annotations

import torch

from e2eplan.opt.newton_torch import BatchObjective, gradient, shifted_cholesky

def implicit_output(
    f: BatchObjective,
    x_star: torch.Tensor,
    params: tuple,
    H: torch.Tensor,
    *,
    damping: float,
    mask: torch.Tensor | None = None,
) -> torch.Tensor:
    """x* with the implicit derivative attached: x* − stopgrad(H + μI)⁻¹ ∇ₓJ(x*, φ).

    ``params`` φ may require grad; H (B, D, D) is ∇²ₓₓJ at x* (from the Newton loop) and μ its
    shift (:func:`e2eplan.opt.newton_torch.shifted_cholesky`), which must be the first try
    μ = damping·max(1, max|diag H|): a matrix that needs more is not positive definite, x* is
    no minimiser there and its derivative is not returned. Samples where ``mask`` is False (not
    converged) or H is so return x* detached: zero gradient. The value differs from x* by one
    damped Newton step, which is zero at an exact stationary point; only that step's gradient
    is used (``x* + (step − step.detach())``), so the returned value is exactly x*.
    """
    x_star = x_star.detach()
    _, g = gradient(f, x_star, params)
    B, D = g.shape
    L, mu, ok = shifted_cholesky(H.detach(), damping)
    scale = H.detach().diagonal(dim1=-2, dim2=-1).abs().amax(-1).clamp_min(1.0)
    ok = ok & (mu <= damping * scale * (1.0 + 1e-12))
    if mask is not None:
        ok = ok & mask
    eye = torch.eye(D, dtype=H.dtype, device=H.device)
    L = torch.where(ok[:, None, None], L, eye.expand(B, D, D))
    step = torch.cholesky_solve(g.unsqueeze(-1), L).squeeze(-1)
    step = torch.where(ok[:, None] & torch.isfinite(step), step, torch.zeros_like(step))
    return x_star - (step - step.detach())
