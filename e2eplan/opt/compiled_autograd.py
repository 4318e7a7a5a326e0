"""The layer's compiled CPU autograd: torch Functions whose forward and backward are numba calls.

:class:`NumbaImplicit` (through :func:`numba_implicit_output`) is the CPU twin of
:func:`e2eplan.opt.implicit.implicit_output`: value x*, backward v = (H + μI)⁻¹ ∂L/∂x* and the
exact mixed derivative ∂/∂φ [vᵀ∇ₓJ] by :func:`e2eplan.opt.kernels.implicit_vjp_batch`, with no
autograd graph of the objective. :class:`NumbaEnergy` is ∫‖jerk‖² dt with its exact gradient
from :func:`e2eplan.opt.kernels.energy_batch`. Both are differentiable once (a second derivative
needs the torch path); tests/opt/test_compiled_backward.py holds them equal to autograd and to
finite differences. Used by :mod:`e2eplan.opt.layer`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch


def float64_array(t: torch.Tensor) -> np.ndarray:
    """A tensor as a contiguous float64 numpy array (detached, on the CPU)."""
    return np.ascontiguousarray(t.detach().double().cpu().numpy())


@dataclass
class NumbaSolution:
    """The CPU path's solutions and what its implicit backward needs (float64 numpy)."""

    x: np.ndarray
    """(B, n) x*."""
    L: np.ndarray
    """(B, n, n) lower Cholesky factor of H + μI (:func:`e2eplan.opt.kernels.finish_batch`)."""
    step_ok: np.ndarray
    """(B,) bool: that factor is the first shift's and the Newton step at x* is finite."""
    problem: tuple
    """(head, tail (B, 3, 3), centers, half (B, M, 3), KernelParams, pieces)."""


class NumbaImplicit(torch.autograd.Function):
    """x* with the implicit derivative of :func:`e2eplan.opt.implicit.implicit_output`, its
    backward compiled (:func:`e2eplan.opt.kernels.implicit_vjp_batch`): no autograd graph of
    the objective, the same gradient (the mixed derivative by hand, exact). Differentiable once
    (a second derivative through the layer needs ``solver="torch"``)."""

    @staticmethod
    def forward(ctx, x, head, tail, centers, half, sol, ok):
        ctx.sol, ctx.ok, ctx.half_shape = sol, ok, tuple(half.shape)
        return x.detach().clone()

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, grad_x):
        from e2eplan.opt import kernels

        sol = ctx.sol
        head, tail, centers, half, prm, pieces = sol.problem
        B, M = centers.shape[:2]
        gh, gt = np.empty((B, 3, 3)), np.empty((B, 3, 3))
        gc, gs = np.empty((B, M, 3)), np.empty((B, M, 3))
        kernels.implicit_vjp_batch(sol.x, float64_array(grad_x), sol.L, ctx.ok, pieces, head, tail, centers,
                                   half, prm, gh, gt, gc, gs)
        if len(ctx.half_shape) == 2:
            gs = gs.sum(-1)
        as_t = lambda a: torch.as_tensor(a, dtype=grad_x.dtype, device=grad_x.device)  # noqa: E731
        need = ctx.needs_input_grad
        return (None, *(as_t(a) if need[i + 1] else None for i, a in enumerate((gh, gt, gc, gs))),
                None, None)


def numba_implicit_output(x_value: torch.Tensor, params: tuple, sol: NumbaSolution,
                          mask: torch.Tensor) -> torch.Tensor:
    """The CPU twin of :func:`e2eplan.opt.implicit.implicit_output` at the polished x*:
    value x*, gradient −(H + μI)⁻¹∇²ₓφJ in ``params`` = (head, tail, centers, half) on the
    samples where ``mask`` and ``sol.step_ok`` hold (zero elsewhere)."""
    ok = np.ascontiguousarray(sol.step_ok & mask.detach().cpu().numpy())
    return NumbaImplicit.apply(x_value, *params, sol, ok)


class NumbaEnergy(torch.autograd.Function):
    """∫‖jerk‖² dt by :func:`e2eplan.opt.kernels.energy_batch`: value and exact gradient in one
    compiled call (no batched dense solve, no autograd graph); differentiable once."""

    @staticmethod
    def forward(ctx, head, tail, q, T):
        from e2eplan.opt import kernels

        kernels.ensure_fresh_cache()
        B, N = T.shape
        E = np.empty(B)
        gh, gt, gq, gT = np.empty((B, 3, 3)), np.empty((B, 3, 3)), np.empty((B, N - 1, 3)), np.empty((B, N))
        kernels.energy_batch(float64_array(head), float64_array(tail), float64_array(q), float64_array(T), E, gh, gt, gq, gT)
        ctx.grads = (gh, gt, gq, gT)
        return torch.as_tensor(E, dtype=T.dtype)

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, grad_E):
        w = grad_E.detach().to(torch.float64).numpy()
        out = []
        for need, g in zip(ctx.needs_input_grad, ctx.grads):
            out.append(torch.as_tensor(w.reshape(-1, *[1] * (g.ndim - 1)) * g, dtype=grad_E.dtype) if need else None)
        return tuple(out)
