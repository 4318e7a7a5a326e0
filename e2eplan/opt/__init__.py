"""Corridor trajectory optimisation: penalties, batched solvers and (later) the torch layer.

``plan_in_cubes`` / ``plan_in_cubes_batch`` (numpy in, numpy out); the torch objective for
autograd is :func:`e2eplan.opt.objective_torch.total_cost`. Importing this package imports no
torch and compiles nothing (numba kernels compile, or load
from the on-disk cache, on the first solve).
"""

from e2eplan.opt.config import DEFAULT_RHO, Limits, SolverOptions
from e2eplan.opt.errors import PlanInputError
from e2eplan.opt.planner import (BatchPlanResult, PlanResult, plan_in_cubes,
                                 plan_in_cubes_batch, warm_start)

__all__ = ["DEFAULT_RHO", "Limits", "SolverOptions", "PlanInputError", "PlanResult",
           "BatchPlanResult", "plan_in_cubes", "plan_in_cubes_batch", "warm_start"]
