"""Corridor trajectory optimisation: penalties, batched solvers and (later) the torch layer.

``plan_in_cubes`` / ``plan_in_cubes_batch`` (numpy in, numpy out); the torch objective for
autograd is :func:`e2eplan.opt.objective_torch.total_cost` (the one objective of
:mod:`e2eplan.opt.objective` on torch tensors). Importing this package imports no
torch and compiles nothing (numba kernels compile, or load
from the on-disk cache, on the first solve).
"""

from e2eplan.opt.config import DEFAULT_RHO, Limits, SolverOptions
from e2eplan.opt.errors import PlanInputError
from e2eplan.opt.planner import (BatchPlanResult, PlanResult, plan_in_cubes,
                                 plan_in_cubes_batch, warm_start)

__all__ = ["CubeTrajectoryLayer", "LayerInfo", "Backward", "DEFAULT_RHO", "Limits", "SolverOptions", "PlanInputError", "PlanResult",
           "BatchPlanResult", "plan_in_cubes", "plan_in_cubes_batch", "warm_start"]


def __getattr__(name: str):
    """``CubeTrajectoryLayer`` and ``LayerInfo`` load torch only when first asked for."""
    if name in ("CubeTrajectoryLayer", "LayerInfo", "Backward"):
        from e2eplan.opt import layer

        return getattr(layer, name)
    raise AttributeError(f"module 'e2eplan.opt' has no attribute {name!r}")
