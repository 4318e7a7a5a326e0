"""Constants shared by the numpy, numba and torch paths of the corridor optimizer."""

NORM_EPS = 1e-12
"""ε of the smooth norm √(v·v + ε) used by every limit penalty (differentiable at v = 0)."""
ARMIJO_C1 = 1e-4
"""Sufficient-decrease constant of the line searches."""
WOLFE_C2 = 0.9
"""Curvature constant of the (weak) Wolfe line search."""

CONVERGED_GRAD = 0
"""Status: ‖∇J‖∞ ≤ grad_tol · max(1, |J|)."""
CONVERGED_COST = 1
"""Status: relative cost decrease over ``past`` iterations below rel_cost_tol."""
MAX_ITER = 2
"""Status: iteration budget spent."""
LINESEARCH_FAILED = 3
"""Status: no step satisfied the line-search conditions (at a non-stationary point)."""
NOT_FINITE = 4
"""Status: a non-finite input or objective."""
STATUS_NAMES = ("converged (gradient)", "converged (cost)", "iteration limit",
                "line search failed", "non-finite input or objective")
"""Human-readable status, indexed by the status code."""
CONVERGED_STATUSES = (CONVERGED_GRAD, CONVERGED_COST)
"""Status codes that count as converged."""
