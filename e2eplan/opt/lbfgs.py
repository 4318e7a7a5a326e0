"""A generic L-BFGS for the numba kernels: two-loop recursion, Lewis–Overton weak-Wolfe search.

:func:`make_lbfgs` closes the loop over one objective ``cost_grad(x, data, grad) -> (J, aux)``
(jitable; writes ∇J into ``grad``, ``aux`` a float carried along, e.g. the energy) and returns
the jitable minimiser ``lbfgs(x, data, prm) -> (J, aux, iterations, evaluations, status)``,
x (n,) updated in place. ``prm`` supplies ``memory``, ``max_iterations``, ``grad_tol``,
``rel_cost_tol``, ``past``, ``max_linesearch`` (a NamedTuple such as
:class:`~e2eplan.opt.kernels.KernelParams`). Nothing here knows about trajectories.

Stops: ‖∇J‖∞ ≤ grad_tol·max(1, |J|) (:attr:`Status.CONVERGED_GRAD`); a relative decrease below
rel_cost_tol over ``past`` iterations (``CONVERGED_COST``); the budget (``MAX_ITER``); no step
satisfying the search (``LINESEARCH_FAILED``); non-finite values (``NOT_FINITE``).
"""

from __future__ import annotations

import math

import numpy as np

from e2eplan.opt.constants import ARMIJO_C1, WOLFE_C2, Status
from e2eplan.traj._jit import jitable

_GRAD = int(Status.CONVERGED_GRAD)
_COST = int(Status.CONVERGED_COST)
_MAX_ITER = int(Status.MAX_ITER)
_LS_FAILED = int(Status.LINESEARCH_FAILED)
_NOT_FINITE = int(Status.NOT_FINITE)


@jitable
def finite(a) -> bool:
    """Every entry of the array is finite."""
    for v in a.ravel():
        if not math.isfinite(v):
            return False
    return True


def make_lbfgs(cost_grad):
    """The L-BFGS minimiser of ``cost_grad`` (see the module docstring)."""

    @jitable
    def lbfgs(x, data, prm):
        n = x.shape[0]
        g = np.empty(n)
        g_new = np.empty(n)
        x_new = np.empty(n)
        d = np.empty(n)
        m = prm.memory
        S = np.zeros((m, n))
        Y = np.zeros((m, n))
        rho_s = np.zeros(m)
        alpha = np.zeros(m)
        hist = np.empty(prm.past + 1)
        f, e = cost_grad(x, data, g)
        evals = 1
        if not (math.isfinite(f) and finite(g)):
            return math.inf, math.inf, 0, evals, _NOT_FINITE
        n_mem = 0
        head_mem = 0
        status = _MAX_ITER
        it = 0
        hist[0] = f
        while it < prm.max_iterations:
            gmax = 0.0
            for k in range(n):
                gmax = max(gmax, abs(g[k]))
            if gmax <= prm.grad_tol * max(1.0, abs(f)):
                status = _GRAD
                break
            # two-loop recursion: d = −H g
            for k in range(n):
                d[k] = -g[k]
            for jj in range(n_mem):
                j = (head_mem - 1 - jj) % m
                a = 0.0
                for k in range(n):
                    a += S[j, k] * d[k]
                a *= rho_s[j]
                alpha[j] = a
                for k in range(n):
                    d[k] -= a * Y[j, k]
            if n_mem > 0:
                j = (head_mem - 1) % m
                yy = 0.0
                for k in range(n):
                    yy += Y[j, k] * Y[j, k]
                gamma = 1.0 / (rho_s[j] * yy)
            else:
                gamma = 1.0 / max(gmax, 1.0)  # first step: at most a unit move
            for k in range(n):
                d[k] *= gamma
            for jj in range(n_mem):
                j = (head_mem - n_mem + jj) % m
                b = 0.0
                for k in range(n):
                    b += Y[j, k] * d[k]
                b *= rho_s[j]
                for k in range(n):
                    d[k] += S[j, k] * (alpha[j] - b)
            dg0 = 0.0
            for k in range(n):
                dg0 += d[k] * g[k]
            if not dg0 < 0.0:  # not a descent direction: restart from steepest descent
                n_mem = 0
                for k in range(n):
                    d[k] = -g[k] / max(gmax, 1.0)
                dg0 = 0.0
                for k in range(n):
                    dg0 += d[k] * g[k]
            # Lewis–Overton bracketing / bisection for the weak Wolfe conditions
            step = 1.0
            lo = 0.0
            hi = math.inf
            accepted = False
            f_new = f
            e_new = e
            for _ in range(prm.max_linesearch):
                for k in range(n):
                    x_new[k] = x[k] + step * d[k]
                f_new, e_new = cost_grad(x_new, data, g_new)
                evals += 1
                dg = 0.0
                for k in range(n):
                    dg += d[k] * g_new[k]
                if not math.isfinite(f_new) or not math.isfinite(dg) \
                        or f_new > f + ARMIJO_C1 * step * dg0:
                    hi = step
                elif dg < WOLFE_C2 * dg0:
                    lo = step
                else:
                    accepted = True
                    break
                if hi < math.inf:
                    step = 0.5 * (lo + hi)
                else:
                    step *= 2.0
                if hi < math.inf and hi - lo <= 1e-16 * max(1.0, hi):
                    break
            if not accepted:
                if lo > 0.0:  # fall back to the best Armijo point
                    for k in range(n):
                        x_new[k] = x[k] + lo * d[k]
                    f_new, e_new = cost_grad(x_new, data, g_new)
                    evals += 1
                else:
                    status = _LS_FAILED
                    break
            # memory update
            j = head_mem % m
            sy = 0.0
            for k in range(n):
                S[j, k] = x_new[k] - x[k]
                Y[j, k] = g_new[k] - g[k]
                sy += S[j, k] * Y[j, k]
            if sy > 1e-16:
                rho_s[j] = 1.0 / sy
                head_mem = (head_mem + 1) % m
                n_mem = min(n_mem + 1, m)
            for k in range(n):
                x[k] = x_new[k]
                g[k] = g_new[k]
            f = f_new
            e = e_new
            it += 1
            hist[it % (prm.past + 1)] = f
            if it >= prm.past:
                f_old = hist[(it - prm.past) % (prm.past + 1)]
                if f_old - f <= prm.rel_cost_tol * max(1.0, abs(f)):
                    status = _COST
                    break
        if not math.isfinite(f):
            return math.inf, math.inf, it, evals, _NOT_FINITE
        return f, e, it, evals, status

    return lbfgs
