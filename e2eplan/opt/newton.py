"""Damped Newton for the numba kernels: Hessian from the analytic gradient, PD shift, Armijo.

:func:`make_newton` closes the loop over one objective ``cost_grad(x, data, grad) -> (J, aux)``
(the same jitable contract as :func:`e2eplan.opt.lbfgs.make_lbfgs`) and returns the jitable
polisher ``newton(x, data, steps, grad_tol, damping, H) -> (J, aux, steps_taken, grad_norm,
status)``: x (n,) updated in place, H (n, n) filled with the Hessian at the returned x (the
matrix the implicit derivative needs, DESIGN §8).

- **Hessian.** Central differences of the analytic gradient, column by column:
  H[:, k] = (∇J(x + h_k e_k) − ∇J(x − h_k e_k)) / 2h_k, h_k = ``FD_STEP``·max(1, |x_k|),
  then symmetrised. 2n gradient evaluations; truncation error O(h²·∂³J) and rounding
  O(ε|∇J|/h), both about 1e-8 relative for the corridor objective (tested against the torch
  Hessian by autograd).
- **Positive-definite shift.** μ = damping·max|diag H|, multiplied by 100 until H + μI has a
  Cholesky factor (:func:`shifted_cholesky`); the torch twin of the whole loop, the same rule,
  is :mod:`e2eplan.opt.newton_torch`.
- **Loop.** Step s = (H + μI)⁻¹∇J, backtracking on J with Armijo (c₁ = ``ARMIJO_C1``) and a
  rounding slack of 1e-12·|J|; stops once ‖∇J‖∞ ≤ grad_tol, when no step is accepted, or after
  ``steps`` steps. The iterate with the smallest ‖∇J‖∞ seen is returned (with its Hessian).

Status: ``CONVERGED_GRAD`` when ‖∇J‖∞ ≤ grad_tol at the end, ``MAX_ITER`` when the budget ran
out, ``LINESEARCH_FAILED`` when no step decreased J, ``NOT_FINITE`` for non-finite values.
"""

from __future__ import annotations

import math

import numpy as np

from e2eplan.opt.constants import ARMIJO_C1, Status
from e2eplan.traj._jit import jitable

FD_STEP = 1e-7
"""Relative step of the central-difference Hessian (see the module docstring)."""

_GRAD = int(Status.CONVERGED_GRAD)
_MAX_ITER = int(Status.MAX_ITER)
_LS_FAILED = int(Status.LINESEARCH_FAILED)
_NOT_FINITE = int(Status.NOT_FINITE)


@jitable
def shifted_cholesky(H, damping, L) -> float:
    """L (n, n) ← lower Cholesky factor of H + μI for the smallest μ = damping·max(1, max|diag H|)
    ·100^k (k = 0…11) that is positive definite; → μ (inf when none was)."""
    n = H.shape[0]
    scale = 1.0
    for i in range(n):
        scale = max(scale, abs(H[i, i]))
    mu = damping * scale
    for _ in range(12):
        ok = True
        for j in range(n):
            s = H[j, j] + mu
            for k in range(j):
                s -= L[j, k] * L[j, k]
            if not s > 0.0:
                ok = False
                break
            L[j, j] = math.sqrt(s)
            for i in range(j + 1, n):
                s = H[i, j]
                for k in range(j):
                    s -= L[i, k] * L[j, k]
                L[i, j] = s / L[j, j]
        if ok:
            for i in range(n):
                for j in range(i + 1, n):
                    L[i, j] = 0.0
            return mu
        mu = mu * 100.0 + 1e-6 * scale
    return math.inf


@jitable
def cholesky_solve(L, b, out) -> None:
    """out (n,) ← (L Lᵀ)⁻¹ b for a lower factor L (n, n)."""
    n = b.shape[0]
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= L[i, k] * out[k]
        out[i] = s / L[i, i]
    for i in range(n - 1, -1, -1):
        s = out[i]
        for k in range(i + 1, n):
            s -= L[k, i] * out[k]
        out[i] = s / L[i, i]


@jitable
def _copy_matrix(src, dst) -> None:
    """dst (n, m) ← src (n, m), element by element (a slice assignment would compile numba's
    shape-mismatch message, seconds of compile for a check that cannot fail here)."""
    for i in range(src.shape[0]):
        for j in range(src.shape[1]):
            dst[i, j] = src[i, j]


def make_newton(cost_grad):
    """The damped Newton polisher of ``cost_grad`` (see the module docstring)."""

    @jitable
    def fd_hessian(x, data, H, xp, gp, gm) -> bool:
        """H (n, n) ← central-difference Hessian of J at x from ∇J; → all entries finite."""
        n = x.shape[0]
        for k in range(n):
            for i in range(n):
                xp[i] = x[i]
            h = FD_STEP * max(1.0, abs(x[k]))
            xp[k] = x[k] + h
            cost_grad(xp, data, gp)
            xp[k] = x[k] - h
            cost_grad(xp, data, gm)
            for i in range(n):
                H[i, k] = (gp[i] - gm[i]) / (2.0 * h)
        for i in range(n):
            for j in range(i):
                m = 0.5 * (H[i, j] + H[j, i])
                H[i, j] = m
                H[j, i] = m
        for i in range(n):
            for j in range(n):
                if not math.isfinite(H[i, j]):
                    return False
        return True

    @jitable
    def newton(x, data, steps, grad_tol, damping, H):
        n = x.shape[0]
        g = np.empty(n)
        g_new = np.empty(n)
        x_new = np.empty(n)
        s = np.empty(n)
        L = np.empty((n, n))
        xp = np.empty(n)
        gp = np.empty(n)
        gm = np.empty(n)
        best_x = x.copy()
        best_H = np.empty((n, n))
        f, e = cost_grad(x, data, g)
        if not math.isfinite(f):
            return math.inf, math.inf, 0, math.inf, _NOT_FINITE
        gn = 0.0
        for k in range(n):
            gn = max(gn, abs(g[k]))
        if not fd_hessian(x, data, H, xp, gp, gm) or not math.isfinite(gn):
            return math.inf, math.inf, 0, math.inf, _NOT_FINITE
        best_f, best_e, best_gn = f, e, gn
        _copy_matrix(H, best_H)
        status = _MAX_ITER
        taken = 0
        while taken < steps:
            if gn <= grad_tol:
                status = _GRAD
                break
            if not math.isfinite(shifted_cholesky(H, damping, L)):
                status = _LS_FAILED
                break
            cholesky_solve(L, g, s)
            slope = 0.0
            for k in range(n):
                slope += g[k] * s[k]
            t = 1.0
            accepted = False
            for _ in range(20):
                for k in range(n):
                    x_new[k] = x[k] - t * s[k]
                f_new, e_new = cost_grad(x_new, data, g_new)
                if math.isfinite(f_new) and f_new <= f - ARMIJO_C1 * t * slope + 1e-12 * max(1.0, abs(f)):
                    accepted = True
                    break
                t *= 0.5
            if not accepted:
                status = _LS_FAILED
                break
            taken += 1
            for k in range(n):
                x[k] = x_new[k]
                g[k] = g_new[k]
            f, e = f_new, e_new
            gn = 0.0
            for k in range(n):
                gn = max(gn, abs(g[k]))
            if not fd_hessian(x, data, H, xp, gp, gm):  # keep the best finite iterate
                status = _LS_FAILED
                break
            if gn < best_gn:
                best_f, best_e, best_gn = f, e, gn
                _copy_matrix(H, best_H)
                for k in range(n):
                    best_x[k] = x[k]
        if best_gn <= grad_tol:
            status = _GRAD
        for k in range(n):
            x[k] = best_x[k]
        _copy_matrix(best_H, H)
        return best_f, best_e, taken, best_gn, status

    return newton
