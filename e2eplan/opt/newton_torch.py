"""The one torch Newton loop: Hessian, positive-definite shift, backtracking, with or without the graph.

The torch twin of :mod:`e2eplan.opt.newton` (the numba polish of the CPU layer), the same rule
in the other language: the shift μ = damping·max(1, max|diag H|)·100^k (k = 0…11, the smallest
with a Cholesky factor; :func:`shifted_cholesky`), the step s = (H + μI)⁻¹∇J, Armijo
backtracking on J with c₁ = ``ARMIJO_C1`` and a rounding slack of 1e-12·max(1, |J|). Everyone
who runs Newton steps in torch calls :func:`newton`:

- the batched torch solver (:func:`e2eplan.opt.solver_torch.newton_solve`; relative gradient
  test, relative cost test, a step cap, last iterate);
- the layer's polish on a GPU (absolute gradient test, the best iterate and its Hessian);
- the layer's ``backward="unroll"`` (``keep_graph=True``: every iterate stays differentiable in
  the parameters; the step lengths are chosen without gradient, they are piecewise constant);

and the backward modes of the layer differ only in what follows the loop (as in theseus): the
implicit derivative (:mod:`e2eplan.opt.implicit`) uses the returned Hessian with the same shift,
the KKT derivative (:mod:`e2eplan.opt.kkt`) the Hessian of its Lagrangian from :func:`hessian`.

**Objective contract.** ``f(x, *params) -> J`` with x (B, n) and every param (B, ...): row b of J
depends on row b of x and of the params only, so the gradient and the Hessian of ΣJ give every
row's own (:func:`gradient`, :func:`hessian`: reverse over reverse, n batched backward passes,
always in grad mode). On a CPU it costs about what vmap over samples of
``torch.func.jacrev(grad)`` cost (0.18 against 0.19 s a call at B = 3; the double backward
through the MINCO solve dominates both), and it avoids the NaN rows torch 2.13 gave for
``torch.func`` transforms under ``torch.no_grad()`` and for vmap of ``torch.func.hessian``.

Status codes: :class:`e2eplan.opt.constants.Status`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import torch

from e2eplan.opt.constants import ARMIJO_C1, Status

BatchObjective = Callable[..., torch.Tensor]
"""f(x (B, n), *params (B, ...)) → J (B,), rows independent."""

SHIFT_TRIES = 12
"""Cholesky attempts of :func:`shifted_cholesky` (μ × 100 each), as the numba twin."""


def gradient(f: BatchObjective, x: torch.Tensor, params: tuple) -> tuple[torch.Tensor, torch.Tensor]:
    """(J (B,), ∇ₓJ (B, n)) at x: one backward pass of ΣJ (rows are independent, so row b of
    ∇ₓΣJ is ∇ₓJ_b); differentiable in the params (and in x) when they require grad."""
    keep = _needs_graph(x, params)
    with torch.enable_grad():
        xr = x if x.requires_grad else x.detach().requires_grad_(True)
        J = f(xr, *params)
        (g,) = torch.autograd.grad(J.sum(), xr, create_graph=keep)
    return (J, g) if keep else (J.detach(), g.detach())


def _needs_graph(x, params) -> bool:
    """The result must stay differentiable: x or a param requires grad (under grad mode)."""
    return torch.is_grad_enabled() and (
        x.requires_grad or any(torch.is_tensor(p) and p.requires_grad for p in params))


def derivatives(f: BatchObjective, x: torch.Tensor, params: tuple):
    """(J (B,), ∇ₓJ (B, n), ∇²ₓₓJ (B, n, n) symmetrised) at x from one forward pass;
    differentiable in the params when they require grad (and in x when x does). The Hessian of
    ΣJ is block diagonal, so the n backward passes of ∇ₓΣJ against the unit vectors e_k
    (batched, ``is_grads_batched``) give every row's block."""
    keep = _needs_graph(x, params)
    with torch.enable_grad():
        xr = x if x.requires_grad else x.detach().requires_grad_(True)
        J = f(xr, *params)
        (g,) = torch.autograd.grad(J.sum(), xr, create_graph=True)
        B, n = g.shape
        unit = torch.eye(n, dtype=g.dtype, device=g.device)[:, None, :].expand(n, B, n)
        (cols,) = torch.autograd.grad(g, xr, grad_outputs=unit, is_grads_batched=True,
                                      create_graph=keep)
    H = cols.permute(1, 0, 2)  # cols[k, b] = ∂g[b, k]/∂x[b]
    H = 0.5 * (H + H.transpose(-1, -2))
    return (J, g, H) if keep else (J.detach(), g.detach(), H.detach())


def hessian(f: BatchObjective, x: torch.Tensor, params: tuple) -> torch.Tensor:
    """∇²ₓₓJ (B, n, n) at x (:func:`derivatives`)."""
    return derivatives(f, x, params)[2]


def shifted_cholesky(H: torch.Tensor, damping: float) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """H (B, n, n) → (L (B, n, n) lower factor of H + μI, μ (B,), ok (B,) bool) for the smallest
    μ = damping·max(1, max|diag H|)·100^k (k < ``SHIFT_TRIES``; μ ← 100μ + 1e-6·scale) that
    is positive definite: :func:`e2eplan.opt.newton.shifted_cholesky`, batched. Where none is
    (or H is not finite) ok is False, L = I and μ = inf. Never NaN."""
    B, n, _ = H.shape
    eye = torch.eye(n, dtype=H.dtype, device=H.device)
    finite = torch.isfinite(H).flatten(1).all(1)
    Hc = torch.where(finite[:, None, None], H, eye.expand(B, n, n))
    scale = Hc.diagonal(dim1=-2, dim2=-1).abs().amax(-1).clamp_min(1.0)
    mu = float(damping) * scale
    L = eye.expand(B, n, n).clone()
    done = ~finite
    for _ in range(SHIFT_TRIES):
        Lk, info = torch.linalg.cholesky_ex(Hc + mu[:, None, None] * eye)
        good = ~done & (info == 0)
        L = torch.where(good[:, None, None], Lk, L)
        done = done | good
        if bool(done.all()):
            break
        mu = torch.where(done, mu, mu * 100.0 + 1e-6 * scale)
    ok = finite & done
    return L, torch.where(ok, mu, torch.full_like(mu, math.inf)), ok


def shifted_solve(H: torch.Tensor, rhs: torch.Tensor, damping: float) -> tuple[torch.Tensor, torch.Tensor]:
    """s = (H + μI)⁻¹ rhs (B, n) with the shift of :func:`shifted_cholesky` → (s, ok (B,));
    s = 0 where not ok. Differentiable in H and rhs (the shift itself is not)."""
    L, mu, ok = shifted_cholesky(H.detach(), damping)
    mu = torch.where(ok, mu, torch.zeros_like(mu))
    eye = torch.eye(H.shape[-1], dtype=H.dtype, device=H.device)
    A = H + mu[:, None, None] * eye
    Lg = torch.linalg.cholesky_ex(A)[0] if H.requires_grad else L
    Lg = torch.where(ok[:, None, None], Lg, eye.expand_as(Lg))
    s = torch.cholesky_solve(rhs.unsqueeze(-1), Lg).squeeze(-1)
    return torch.where(ok[:, None] & torch.isfinite(s), s, torch.zeros_like(s)), ok


@dataclass
class NewtonResult:
    """What :func:`newton` returns (tensors on x0's device)."""

    x: torch.Tensor
    """(B, n) the returned iterate (differentiable in the params with ``keep_graph``)."""
    cost: torch.Tensor
    """(B,) J at x (inf where not finite)."""
    grad_norm: torch.Tensor
    """(B,) ‖∇ₓJ‖∞ at x (inf where not finite)."""
    hessian: torch.Tensor
    """(B, n, n) ∇²ₓₓJ at x, detached (the identity where not finite)."""
    iterations: torch.Tensor
    """(B,) int64 accepted steps."""
    status: torch.Tensor
    """(B,) int64 :class:`~e2eplan.opt.constants.Status`."""


def newton(f: BatchObjective, x0: torch.Tensor, params: tuple, *, steps: int, grad_tol: float,
           damping: float, relative_tol: bool = False, rel_cost_tol: float = 0.0,
           max_step: float = math.inf, backtracks: int = 20, keep_best: bool = False,
           keep_graph: bool = False) -> NewtonResult:
    """Damped Newton on B problems at once from x0 (B, n).

    A problem stops when ‖∇J‖∞ ≤ grad_tol (× max(1, |J|) with ``relative_tol``) —
    ``CONVERGED_GRAD`` —, when its decrease falls to rel_cost_tol·max(1, |J|) or below
    (``CONVERGED_COST``, only when rel_cost_tol > 0), when no backtracking step of
    ``backtracks`` halvings decreases J (``LINESEARCH_FAILED``), or after ``steps`` steps
    (``MAX_ITER``); non-finite input: ``NOT_FINITE``, x = 0. Steps are capped at ``max_step`` in
    ∞-norm. ``keep_best``: return the iterate with the smallest ‖∇J‖∞ seen (the polish), else
    the last. ``keep_graph``: x stays differentiable in the params through every step (the
    unrolled backward); otherwise everything is detached.
    """
    B, n = x0.shape
    dev = x0.device
    live = tuple(params) if keep_graph else tuple(p.detach() for p in params)
    fixed = tuple(p.detach() for p in params)
    x = x0.clone() if keep_graph else x0.detach().clone()
    iters = torch.zeros(B, dtype=torch.int64, device=dev)
    status = torch.full((B,), int(Status.MAX_ITER), dtype=torch.int64, device=dev)

    def state(x):
        """J, g (with the graph when keep_graph), H (detached unless keep_graph)."""
        J, g, H = derivatives(f, x if keep_graph else x.detach(), live)
        ok = torch.isfinite(J) & torch.isfinite(g).all(-1) & torch.isfinite(H).flatten(1).all(1)
        return J, g, H, ok

    J, g, H, finite = state(x)
    status[~finite] = int(Status.NOT_FINITE)
    active = finite.clone()
    x = torch.where(finite[:, None], x, torch.zeros_like(x))
    gn = torch.where(finite, g.detach().abs().amax(-1), torch.full_like(J.detach(), math.inf))
    best = (x, J, gn, H) if keep_best else None
    for _ in range(steps):
        tol = grad_tol * (J.detach().abs().clamp_min(1.0) if relative_tol else 1.0)
        done = active & (gn <= tol)
        status[done] = int(Status.CONVERGED_GRAD)
        active = active & ~done
        if not bool(active.any()):
            break
        Hs = torch.where(active[:, None, None] & finite[:, None, None], H,
                         torch.eye(n, dtype=H.dtype, device=dev).expand_as(H))
        gs = torch.where(active[:, None], g, torch.zeros_like(g))
        s, ok = shifted_solve(Hs, gs, damping)
        if math.isfinite(max_step):
            s = s * (max_step / s.detach().abs().amax(-1, keepdim=True).clamp_min(max_step))
        with torch.no_grad():
            sd, Jd = s.detach(), J.detach()
            slope = (g.detach() * sd).sum(-1)
            t = torch.ones(B, dtype=x.dtype, device=dev)
            pending = active & ok
            accepted = torch.zeros_like(active)
            J_new = Jd.clone()
            for _ls in range(backtracks):
                Jt = f(x.detach() - t[:, None] * sd, *fixed)
                good = pending & torch.isfinite(Jt) & (
                    Jt <= Jd - ARMIJO_C1 * t * slope + 1e-12 * Jd.abs().clamp_min(1.0))
                accepted |= good
                J_new = torch.where(good, Jt, J_new)
                pending &= ~good
                if not bool(pending.any()):
                    break
                t = torch.where(pending, 0.5 * t, t)
            t = torch.where(accepted, t, torch.zeros_like(t))
        failed = active & ~accepted
        status[failed] = int(Status.LINESEARCH_FAILED)
        iters += accepted.long()
        small = accepted & ((Jd - J_new) <= rel_cost_tol * J_new.abs().clamp_min(1.0)) \
            if rel_cost_tol > 0 else torch.zeros_like(accepted)
        x = x - t[:, None] * s
        J2, g2, H2, fin2 = state(x)
        keep = accepted & fin2
        J = torch.where(keep, J2, J)
        g = torch.where(keep[:, None], g2, g)
        H = torch.where(keep[:, None, None], H2, H)
        gn = torch.where(keep, g2.detach().abs().amax(-1), gn)
        status[accepted & ~fin2] = int(Status.LINESEARCH_FAILED)
        status[small & fin2] = int(Status.CONVERGED_COST)
        active = active & keep & ~small
        if keep_best:
            better = keep & (gn < best[2])
            best = (torch.where(better[:, None], x, best[0]), torch.where(better, J, best[1]),
                    torch.where(better, gn, best[2]), torch.where(better[:, None, None], H, best[3]))
    if keep_best:
        x, J, gn, H = best
    tol = grad_tol * (J.detach().abs().clamp_min(1.0) if relative_tol else 1.0)
    status = torch.where(finite & (gn <= tol), torch.full_like(status, int(Status.CONVERGED_GRAD)), status)
    eye = torch.eye(n, dtype=H.dtype, device=dev).expand_as(H)
    return NewtonResult(
        x=x, cost=torch.where(finite, J.detach(), torch.full_like(J.detach(), math.inf)),
        grad_norm=torch.where(finite, gn, torch.full_like(gn, math.inf)),
        hessian=torch.where(finite[:, None, None], H.detach(), eye), iterations=iters,
        status=status)
