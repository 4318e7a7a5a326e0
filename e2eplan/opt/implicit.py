"""Implicit differentiation of a batched unconstrained minimiser (DESIGN §8).

At a minimiser x*(φ) of J(x, φ), ∇ₓJ(x*, φ) = 0, so dx*/dφ = −(∇²ₓₓJ)⁻¹ ∇²ₓφ J. Autograd gives
exactly this from the expression

    x_out = x* − stopgrad(H + εI)⁻¹ · ∇ₓJ(x*, φ)

whose value is x* (up to one Newton step, which is a polish) and whose derivative in φ is the
implicit one. Only ∇ₓJ is differentiated once more (a mixed second derivative), never the
iterations that found x*, so memory and time do not grow with the iteration count.

All functions are batched: x is (B, D), J returns (B,); samples are independent, so the Hessian
of ΣJ is block diagonal and one backward pass per coordinate gives every sample's (D, D) block.
"""

from __future__ import annotations

from collections.abc import Callable

import torch

Objective = Callable[[torch.Tensor], torch.Tensor]
"""x (B, D) → J (B,); closes over the parameters φ (which may require grad)."""


def batched_grad(objective: Objective, x: torch.Tensor, *, create_graph: bool) -> torch.Tensor:
    """∇ₓJ (B, D) at x (B, D); with ``create_graph`` the result is differentiable again."""
    with torch.enable_grad():
        x = x if x.requires_grad else x.detach().requires_grad_(True)
        J = objective(x)
        (g,) = torch.autograd.grad(J.sum(), x, create_graph=create_graph)
    return g


def batched_hessian(objective: Objective, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(J (B,), ∇ₓJ (B, D), ∇²ₓₓJ (B, D, D)) at x, detached; D backward passes over the batch."""
    with torch.enable_grad():
        xr = x.detach().requires_grad_(True)
        J = objective(xr)
        (g,) = torch.autograd.grad(J.sum(), xr, create_graph=True)
        D = x.shape[-1]
        cols = []
        for d in range(D):
            (h,) = torch.autograd.grad(g[:, d].sum(), xr, retain_graph=d < D - 1, allow_unused=True)
            cols.append(torch.zeros_like(xr) if h is None else h)
        H = torch.stack(cols, dim=-1)
    H = 0.5 * (H + H.transpose(-1, -2))
    return J.detach(), g.detach(), H.detach()


def damped_solve(H: torch.Tensor, rhs: torch.Tensor, damping: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Solve (H + μI) s = rhs per sample, μ ≥ ``damping`` raised until H + μI is positive definite.

    H (B, D, D), rhs (B, D). Returns s (B, D) and ok (B,) bool (False where no μ up to 1e6·scale
    worked; s is then 0). Never NaN.
    """
    B, D = rhs.shape
    eye = torch.eye(D, dtype=H.dtype, device=H.device).expand(B, D, D)
    scale = H.diagonal(dim1=-2, dim2=-1).abs().amax(-1).clamp_min(1.0)
    mu = torch.full((B,), float(damping), dtype=H.dtype, device=H.device) * scale
    s = torch.zeros_like(rhs)
    done = torch.zeros(B, dtype=torch.bool, device=H.device)
    finite = torch.isfinite(H).all(-1).all(-1) & torch.isfinite(rhs).all(-1)
    for _ in range(12):
        todo = ~done & finite
        if not bool(todo.any()):
            break
        A = H[todo] + mu[todo, None, None] * eye[todo]
        L, info = torch.linalg.cholesky_ex(A)
        good = info == 0
        idx = todo.nonzero().squeeze(-1)
        if bool(good.any()):
            sol = torch.cholesky_solve(rhs[idx[good]].unsqueeze(-1), L[good]).squeeze(-1)
            s[idx[good]] = sol
            done[idx[good]] = True
        mu[idx[~good]] *= 100.0
    return torch.where(torch.isfinite(s), s, torch.zeros_like(s)), done


def pd_shift(H: torch.Tensor, damping: float) -> torch.Tensor:
    """μ (B,) ≥ damping·max|diag H| such that H + μI is positive definite (Cholesky tries, ×100 each).

    Non-finite H get μ = 0 (the caller masks them)."""
    B, D, _ = H.shape
    eye = torch.eye(D, dtype=H.dtype, device=H.device)
    finite = torch.isfinite(H).flatten(1).all(1)
    Hc = torch.where(finite[:, None, None], H, eye.expand(B, D, D))
    scale = Hc.diagonal(dim1=-2, dim2=-1).abs().amax(-1).clamp_min(1.0)
    mu = float(damping) * scale
    for _ in range(12):
        _, info = torch.linalg.cholesky_ex(Hc + mu[:, None, None] * eye)
        bad = info != 0
        if not bool(bad.any()):
            break
        mu = torch.where(bad, mu * 100.0 + 1e-6 * scale, mu)
    return torch.where(finite, mu, torch.zeros_like(mu))


def newton_polish(
    objective: Objective,
    x: torch.Tensor,
    *,
    steps: int,
    damping: float,
    grad_tol: float,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """A few damped Newton steps with backtracking, per sample, to shrink ‖∇J‖ before differentiating.

    Returns the iterate with the smallest gradient seen per sample: (x (B, D) detached,
    grad_norm (B,) = ‖∇J‖∞ at x, H (B, D, D) at x).
    """
    x = x.detach().clone()
    J, g, H = batched_hessian(objective, x)
    best_x, best_g, best_H = x.clone(), g.abs().amax(-1), H.clone()
    for _ in range(steps):
        gn = g.abs().amax(-1)
        active = gn > grad_tol
        if not bool(active.any()):
            break
        step, ok = damped_solve(H, g, damping)
        t = torch.ones(x.shape[0], dtype=x.dtype, device=x.device)
        accepted = torch.zeros_like(active)
        with torch.no_grad():
            for _ in range(8):
                trial = x - t[:, None] * step
                Jt = objective(trial)
                better = active & ok & ~accepted & torch.isfinite(Jt) & (Jt <= J - 1e-4 * t * (g * step).sum(-1) + 1e-12 * J.abs().clamp_min(1.0))
                x = torch.where(better[:, None], trial, x)
                accepted |= better
                if bool((accepted | ~active | ~ok).all()):
                    break
                t = torch.where(accepted, t, 0.5 * t)
        if not bool(accepted.any()):
            break
        J, g, H = batched_hessian(objective, x)
        gn = g.abs().amax(-1)
        improved = gn < best_g
        best_x = torch.where(improved[:, None], x, best_x)
        best_H = torch.where(improved[:, None, None], H, best_H)
        best_g = torch.where(improved, gn, best_g)
    return best_x, best_g, best_H


def implicit_output(
    objective: Objective,
    x_star: torch.Tensor,
    H: torch.Tensor,
    *,
    damping: float,
    mask: torch.Tensor | None = None,
) -> torch.Tensor:
    """x* with the implicit derivative attached: x* − stopgrad(H + εI)⁻¹ ∇ₓJ(x*, φ).

    ``objective`` must build J from parameters φ that require grad. Samples where ``mask`` is
    False (not converged) return x* detached: zero gradient. The value differs from x* by one
    damped Newton step, which is zero at an exact stationary point; only that step's gradient
    is used (``x* + (step − step.detach())``), so the returned value is exactly x*.
    """
    x_star = x_star.detach()
    with torch.enable_grad():
        xr = x_star.clone().requires_grad_(True)
        J = objective(xr)
        (g,) = torch.autograd.grad(J.sum(), xr, create_graph=True)
    B, D = g.shape
    eye = torch.eye(D, dtype=H.dtype, device=H.device)
    A = H.detach() + damping * H.diagonal(dim1=-2, dim2=-1).abs().amax(-1).clamp_min(1.0)[:, None, None] * eye
    L, info = torch.linalg.cholesky_ex(A)
    ok = info == 0
    if mask is not None:
        ok = ok & mask
    L = torch.where(ok[:, None, None], L, eye.expand(B, D, D))
    step = torch.cholesky_solve(g.unsqueeze(-1), L).squeeze(-1)
    step = torch.where(ok[:, None] & torch.isfinite(step), step, torch.zeros_like(step))
    return x_star - (step - step.detach())
