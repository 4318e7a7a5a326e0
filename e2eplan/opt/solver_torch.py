"""Batched torch solver of the corridor problem: modified Newton with a backtracking line search.

For B problems at once on any device (CPU or GPU; nothing is pinned to the CPU). Each iteration
takes the per-problem Hessian of :func:`e2eplan.opt.objective_torch.cost_x` by ``torch.func``
(n = 4N − 3 = 13 variables for N = 4), replaces its eigenvalues by max(|λ|, δ·max|λ|) (a
descent direction even where J is not convex), and backtracks (Armijo) per problem. Newton
needs ~10–40 iterations where L-BFGS needs ~100–300, so the number of kernel launches, which
bounds a batched GPU solve, stays small; on one CPU core the numba L-BFGS is faster.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from e2eplan.opt.config import DEFAULT_RHO, Limits, SolverOptions
from e2eplan.opt.constants import (ARMIJO_C1, CONVERGED_COST, CONVERGED_GRAD,
                                   LINESEARCH_FAILED, MAX_ITER, NOT_FINITE)
from e2eplan.opt.objective_torch import cost_x, durations, split_x
from e2eplan.opt.problem import finish, pack_params, pack_x, warm_start
from e2eplan.traj import minco_torch

BACKTRACK_STEPS = 30
"""Largest number of step halvings of one Newton line search."""
MAX_STEP = 2.0
"""Largest component of a Newton step (m for q, unitless for τ), a trust-region cap."""


def _single(x, h, t, c, hf, limits, rho, options):
    return cost_x(x[None], h[None], t[None], c[None], hf[None], limits, rho, options)[0]


def newton_solve(x0: torch.Tensor, head, tail, centers, half, limits: Limits | None = None,
                 rho: float = DEFAULT_RHO, options: SolverOptions | None = None,
                 max_iterations: int = 60):
    """x0 (B, 4N−3) → (x (B, n), cost (B,), iterations (B,), status (B,)) tensors on x0's
    device; a problem stops when ‖∇J‖∞ ≤ grad_tol·max(1, |J|) or its relative decrease falls
    below rel_cost_tol. Works without gradients tracked (the layer differentiates afterwards)."""
    limits = Limits() if limits is None else limits
    options = SolverOptions() if options is None else options

    def f(x, h, t, c, hf):
        return _single(x, h, t, c, hf, limits, rho, options)

    grad_fn = torch.func.vmap(torch.func.grad_and_value(f))
    # reverse-over-reverse: vmap of torch.func.hessian (forward-over-reverse) gave NaN rows for
    # some samples in torch 2.13 while each per-sample Hessian was finite
    hess_fn = torch.func.vmap(torch.func.jacrev(torch.func.grad(f)))
    batch_cost = lambda x: cost_x(x, head, tail, centers, half, limits, rho, options)  # noqa: E731
    B, n = x0.shape
    dev = x0.device
    x = x0.detach().clone()
    iters = torch.zeros(B, dtype=torch.int64, device=dev)
    status = torch.full((B,), MAX_ITER, dtype=torch.int64, device=dev)
    active = torch.ones(B, dtype=torch.bool, device=dev)
    with torch.no_grad():
        g, fx = grad_fn(x, head, tail, centers, half)
    bad = ~torch.isfinite(fx) | ~torch.isfinite(g).all(-1)
    status[bad] = NOT_FINITE
    active &= ~bad
    x = torch.where(bad[:, None], torch.zeros_like(x), x)
    for _ in range(max_iterations):
        gmax = g.abs().amax(-1)
        done = active & (gmax <= options.grad_tol * fx.abs().clamp(min=1.0))
        status[done] = CONVERGED_GRAD
        active &= ~done
        if not bool(active.any()):
            break
        # not under no_grad: torch.func's jacrev there gave NaN rows / internal asserts (2.13)
        H = hess_fn(x.detach(), head.detach(), tail.detach(), centers.detach(), half.detach()).detach()
        H = 0.5 * (H + H.transpose(-1, -2))
        H = torch.where(torch.isfinite(H), H, torch.zeros_like(H))
        evals, evecs = torch.linalg.eigh(H)
        floor = options.newton_damping * evals.abs().amax(-1, keepdim=True).clamp(min=1e-8)
        eig = torch.maximum(evals.abs(), floor)
        d = -(evecs @ ((evecs.transpose(-1, -2) @ g[..., None])[..., 0] / eig)[..., None])[..., 0]
        d = d * (MAX_STEP / d.abs().amax(-1, keepdim=True).clamp(min=MAX_STEP))
        dg = (d * g).sum(-1)
        step = torch.ones(B, dtype=x.dtype, device=dev)
        pending = active.clone()
        x_new = x.clone()
        f_new = fx.clone()
        for _ls in range(BACKTRACK_STEPS):
            with torch.no_grad():
                trial = x + step[:, None] * d
                ft = batch_cost(trial)
            ok = pending & torch.isfinite(ft) & (ft <= fx + ARMIJO_C1 * step * dg)
            x_new = torch.where(ok[:, None], trial, x_new)
            f_new = torch.where(ok, ft, f_new)
            pending &= ~ok
            if not bool(pending.any()):
                break
            step = torch.where(pending, 0.5 * step, step)
        failed = pending & active
        status[failed] = LINESEARCH_FAILED
        moved = active & ~failed
        iters += moved.long()
        small = moved & ((fx - f_new) <= options.rel_cost_tol * f_new.abs().clamp(min=1.0))
        x = torch.where(moved[:, None], x_new, x)
        with torch.no_grad():
            g_all, f_all = grad_fn(x, head, tail, centers, half)
        g = torch.where(moved[:, None], g_all, g)
        fx = torch.where(moved, f_all, fx)
        status[small] = CONVERGED_COST
        active &= ~(failed | small)
    fx = torch.where(status == NOT_FINITE, torch.full_like(fx, math.inf), fx)
    return x, fx, iters, status


def solve_torch_numpy(head, tail, centers, half, limits: Limits, rho: float,
                      options: SolverOptions, pieces: int, device=None,
                      dtype=torch.float64, init=None):
    """numpy batch (validated by :func:`e2eplan.opt.problem.prepare_batch`) → BatchPlanResult,
    solved with :func:`newton_solve` on ``device`` (default: CUDA when present, else CPU)."""
    from e2eplan.opt import dense, kernels

    if device is None:
        device = "cuda" if torch.cuda.is_available() else "cpu"
    q0, T0 = warm_start(head, tail, centers, pieces, options) if init is None else init
    x0 = pack_x(q0, T0, options)
    tt = lambda a: torch.as_tensor(a, dtype=dtype, device=device)  # noqa: E731
    h, t, c, hf = tt(head), tt(tail), tt(centers), tt(half)
    x, cost, iters, status = newton_solve(tt(x0), h, t, c, hf, limits, rho, options,
                                          max_iterations=options.max_iterations)
    with torch.no_grad():
        q, tau = split_x(x, pieces)
        T = durations(tau, options)
        coeffs = minco_torch.coefficients(h, t, q, T)
        energy = minco_torch.energy(coeffs, T)
    x_np = x.double().cpu().numpy()
    T_np = np.ascontiguousarray(T.double().cpu().numpy())
    c_np = np.ascontiguousarray(coeffs.double().cpu().numpy().reshape(x_np.shape[0], -1, 3))
    status_np = status.cpu().numpy()
    energy_np = energy.double().cpu().numpy()
    cost_np = cost.double().cpu().numpy()
    finite = np.isfinite(c_np).all((1, 2)) & np.isfinite(T_np).all(1) & np.isfinite(cost_np)
    status_np = np.where(finite, status_np, NOT_FINITE)
    kernels.ensure_fresh_cache()
    viol = np.empty(x_np.shape[0])
    dense.dense_check_batch(pieces, np.where(finite[:, None, None], c_np, 0.0),
                              np.where(finite[:, None], T_np, 1.0), head, centers, half,
                              pack_params(limits, options, rho, centers.shape[1] // pieces),
                              viol)
    viol = np.where(finite, viol, math.inf)
    cost_np = np.where(finite, cost_np, math.inf)
    energy_np = np.where(finite, energy_np, math.inf)
    return finish(x_np, x0, T_np, c_np, cost_np, energy_np, iters.cpu().numpy(), status_np,
                   viol, pieces, options)
