"""Batched torch solver of the corridor problem: the Newton loop of :mod:`e2eplan.opt.newton_torch`.

For B problems at once on any device (CPU or GPU; nothing is pinned to the CPU, nothing goes
through numpy in :func:`solve_torch`). Each iteration takes the per-problem Hessian of
:func:`e2eplan.opt.objective_torch.cost_x` (n = 4N − 3 = 13 variables for N = 4), shifts it to
positive definite (the rule of the numba polish) and backtracks (Armijo) per problem, with the
step capped at ``MAX_STEP``. Newton needs ~10–40 iterations where L-BFGS needs ~100–300, so
the number of kernel launches, which bounds a batched GPU solve, stays small; on one CPU core
the numba L-BFGS is faster.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from e2eplan.opt.config import DEFAULT_RHO, Limits, SolverOptions
from e2eplan.opt.constants import NOT_FINITE
from e2eplan.opt.newton_torch import newton
from e2eplan.opt.objective_torch import cost_x, dense_violation, durations, join_x, ops, split_x
from e2eplan.opt.problem import finish, pack_x, warm_start
from e2eplan.traj import minco_torch, timemap

BACKTRACK_STEPS = 30
"""Largest number of step halvings of one Newton line search."""
MAX_STEP = 2.0
"""Largest component of a Newton step (m for q, unitless for τ), a trust-region cap."""


def newton_solve(x0: torch.Tensor, head, tail, centers, half, limits: Limits | None = None,
                 rho: float = DEFAULT_RHO, options: SolverOptions | None = None,
                 max_iterations: int = 60):
    """x0 (B, 4N−3) → (x (B, n), cost (B,), iterations (B,), status (B,)) tensors on x0's
    device; a problem stops when ‖∇J‖∞ ≤ grad_tol·max(1, |J|) or its decrease falls below
    rel_cost_tol·max(1, |J|). No gradient flows (the layer differentiates afterwards)."""
    limits = Limits() if limits is None else limits
    options = SolverOptions() if options is None else options

    def f(x, h, t, c, hf):
        return cost_x(x, h, t, c, hf, limits, rho, options)

    r = newton(f, x0, (head, tail, centers, half), steps=max_iterations,
               grad_tol=options.grad_tol, relative_tol=True, rel_cost_tol=options.rel_cost_tol,
               damping=options.newton_damping, max_step=MAX_STEP, backtracks=BACKTRACK_STEPS)
    return r.x.detach(), r.cost, r.iterations, r.status


def warm_start_x(head, tail, centers, pieces: int, options: SolverOptions) -> torch.Tensor:
    """The warm start (:func:`e2eplan.opt.problem.warm_start`) as x (B, 4N−3) on the inputs'
    device."""
    q0, T0 = warm_start(head, tail, centers, pieces, options, ops())
    tau = timemap.T_to_tau((T0 - options.duration_floor).clamp(min=1e-9))
    return join_x(q0, tau)


@dataclass
class TorchSolution:
    """What :func:`solve_torch` returns, tensors on the inputs' device."""

    x: torch.Tensor
    """(B, 4N−3) the solution (the finite part of the start where the problem was not finite)."""
    T: torch.Tensor
    """(B, N) piece durations."""
    coeffs: torch.Tensor
    """(B, N, 6, 3) MINCO coefficients (0 where not finite)."""
    cost: torch.Tensor
    """(B,) J (inf where not finite)."""
    energy: torch.Tensor
    """(B,) ∫‖jerk‖² (inf where not finite)."""
    iterations: torch.Tensor
    """(B,) int64 Newton iterations."""
    status: torch.Tensor
    """(B,) int64 :class:`~e2eplan.opt.constants.Status`."""
    max_violation: torch.Tensor
    """(B,) the dense check (:func:`~e2eplan.opt.objective_torch.dense_violation`; inf where
    not finite)."""


def solve_torch(head, tail, centers, half, limits: Limits, rho: float, options: SolverOptions,
                pieces: int, x0: torch.Tensor | None = None) -> TorchSolution:
    """Tensors in (head, tail (B, 3, 3), centers, half (B, Nλ, 3), finite, float64 advised),
    tensors out on the same device: the warm start (or x0), :func:`newton_solve`, the
    coefficients and the dense check."""
    start = warm_start_x(head, tail, centers, pieces, options) if x0 is None else x0
    start = torch.where(torch.isfinite(start), start, torch.zeros_like(start))
    x, cost, iters, status = newton_solve(start, head, tail, centers, half, limits, rho,
                                          options, max_iterations=options.max_iterations)
    with torch.no_grad():
        q, tau = split_x(x, pieces)
        T = durations(tau, options)
        coeffs = minco_torch.coefficients(head, tail, q, T)
        energy = minco_torch.energy(coeffs, T)
        viol = dense_violation(coeffs, T, head, centers, half, limits, options.check_samples)
    finite = (torch.isfinite(coeffs).flatten(1).all(1) & torch.isfinite(T).all(1)
              & torch.isfinite(cost) & (status != NOT_FINITE))
    inf = torch.full_like(cost, math.inf)
    status = torch.where(finite, status, torch.full_like(status, NOT_FINITE))
    return TorchSolution(x=torch.where(finite[:, None], x, start), T=T,
                         coeffs=torch.where(finite[:, None, None, None], coeffs, torch.zeros_like(coeffs)),
                         cost=torch.where(finite, cost, inf), energy=torch.where(finite, energy, inf),
                         iterations=iters, status=status, max_violation=torch.where(finite, viol, inf))


def solve_torch_numpy(head, tail, centers, half, limits: Limits, rho: float,
                      options: SolverOptions, pieces: int, device=None,
                      dtype=torch.float64, init=None):
    """numpy batch (validated by :func:`e2eplan.opt.problem.prepare_batch`) → BatchPlanResult,
    solved with :func:`solve_torch` on ``device`` (default: CUDA when present, else CPU)."""
    if device is None:
        device = "cuda" if torch.cuda.is_available() else "cpu"
    tt = lambda a: torch.as_tensor(a, dtype=dtype, device=device)  # noqa: E731
    h, t, c, hf = tt(head), tt(tail), tt(centers), tt(half)
    x0 = None if init is None else tt(pack_x(init[0], init[1], options))
    sol = solve_torch(h, t, c, hf, limits, rho, options, pieces, x0=x0)
    np_ = lambda a: np.ascontiguousarray(a.detach().double().cpu().numpy())  # noqa: E731
    x_np = np_(sol.x)
    B = x_np.shape[0]
    return finish(x_np, x_np.copy(), np_(sol.T), np_(sol.coeffs).reshape(B, -1, 3), np_(sol.cost),
                  np_(sol.energy), sol.iterations.cpu().numpy(), sol.status.cpu().numpy(),
                  np_(sol.max_violation), pieces, options)
