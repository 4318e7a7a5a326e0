"""Constants shared by the numpy, numba and torch paths of the corridor optimizer."""

from enum import IntEnum

NORM_EPS = 1e-12
"""ε of the smooth norm √(v·v + ε) used by every limit penalty (differentiable at v = 0)."""
ARMIJO_C1 = 1e-4
"""Sufficient-decrease constant of the line searches."""
WOLFE_C2 = 0.9
"""Curvature constant of the (weak) Wolfe line search."""


class Status(IntEnum):
    """Solver status of one problem (the kernels store the integer values)."""

    CONVERGED_GRAD = 0
    """‖∇J‖∞ ≤ grad_tol · max(1, |J|)."""
    CONVERGED_COST = 1
    """Relative cost decrease over ``past`` iterations below rel_cost_tol."""
    MAX_ITER = 2
    """Iteration budget spent."""
    LINESEARCH_FAILED = 3
    """No step satisfied the line-search conditions (at a non-stationary point)."""
    NOT_FINITE = 4
    """A non-finite input or objective."""

    @property
    def converged(self) -> bool:
        """The status counts as converged."""
        return self in (Status.CONVERGED_GRAD, Status.CONVERGED_COST)


CONVERGED_GRAD = int(Status.CONVERGED_GRAD)
CONVERGED_COST = int(Status.CONVERGED_COST)
MAX_ITER = int(Status.MAX_ITER)
LINESEARCH_FAILED = int(Status.LINESEARCH_FAILED)
NOT_FINITE = int(Status.NOT_FINITE)
"""Integer values of :class:`Status` (for numpy / torch comparisons and the kernels)."""
STATUS_NAMES = ("converged (gradient)", "converged (cost)", "iteration limit",
                "line search failed", "non-finite input or objective")
"""Human-readable status, indexed by the status code."""
CONVERGED_STATUSES = (CONVERGED_GRAD, CONVERGED_COST)
"""Status codes that count as converged."""
