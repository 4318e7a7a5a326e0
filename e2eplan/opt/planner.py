"""Plan a MINCO trajectory inside a chain of cubes: ``plan_in_cubes`` and its batched form.

The heavy lifting is in :mod:`e2eplan.opt.kernels` (numba, compiled on the first call and
cached on disk): the warm start (waypoints at the cube centres, durations from path length /
``init_speed``; :func:`~e2eplan.opt.problem.warm_start` is its numpy twin), the solve and the
dense check run in one compiled call per problem or per batch; validation, packing and the
result types are :mod:`e2eplan.opt.problem`. Everything is float64 numpy in and out. The torch
batched path (GPU-capable) is :mod:`e2eplan.opt.solver_torch`, reachable here with
``backend="torch"``.
"""

from __future__ import annotations

import numpy as np

from e2eplan.opt.config import DEFAULT_RHO, Limits, SolverOptions
from e2eplan.opt.constants import CONVERGED_STATUSES
from e2eplan.opt.errors import PlanInputError
from e2eplan.opt.problem import (BatchPlanResult, PlanResult, as_float_array,  # noqa: F401
                                 check_init, finish, pack_params, pack_x, prepare_batch,
                                 validate_options, warm_start)
from e2eplan.opt.rows import run_rows


def plan_in_cubes_batch(head, tail, centers, half, limits: Limits | None = None, *,
                        rho: float = DEFAULT_RHO, options: SolverOptions | None = None,
                        pieces: int = 4, backend: str = "numba", device=None,
                        init=None) -> BatchPlanResult:
    """B corridor problems at once.

    head (B, 3, 3) rows p, v, a; tail (B, 3, 3) (None: last cube centre at rest);
    centers (B, Nλ, 3); half (B, Nλ) cube half sides or (B, Nλ, 3) box half extents (> 0).
    backend "numba" (CPU, problems over threads: :mod:`e2eplan.opt.rows`) or "torch" (batched modified Newton, on
    ``device``; see :mod:`e2eplan.opt.solver_torch`). ``init`` = (q0 (B, N−1, 3), T0 (B, N))
    replaces the warm start. A failed solve is flagged (converged False, cost inf when the
    input was not finite), never NaN; unusable shapes or settings raise PlanInputError."""
    limits = Limits() if limits is None else limits
    options = SolverOptions() if options is None else options
    validate_options(limits, options, rho)
    head, tail, centers, half, lam = prepare_batch(head, tail, centers, half, pieces, options)
    validate_options(limits, options, rho, lam)
    B = centers.shape[0]
    init = check_init(init, B, pieces, options)
    if backend == "torch":
        from e2eplan.opt.solver_torch import solve_torch_numpy

        return solve_torch_numpy(head, tail, centers, half, limits, rho, options, pieces,
                                 device=device, init=init)
    if backend != "numba":
        raise PlanInputError(f"backend must be 'numba' or 'torch', got {backend!r}")
    from e2eplan.opt import kernels

    kernels.ensure_fresh_cache()
    x = np.empty((B, 4 * pieces - 3)) if init is None else pack_x(init[0], init[1], options)
    T, c, cost, energy, iters, status, viol = _plan_rows(
        x, init is None, pieces, head, tail, centers, half, pack_params(limits, options, rho, lam), options)
    return BatchPlanResult(q=x[:, :3 * (pieces - 1)].reshape(B, pieces - 1, 3), T=T,
                           coeffs=c.reshape(B, pieces, 6, 3), cost=cost, energy=energy,
                           converged=np.isin(status, CONVERGED_STATUSES),
                           iterations=iters, max_violation=viol,
                           feasible=viol <= options.feasibility_tol, status=status)


def _plan_rows(x, warm: bool, pieces: int, head, tail, centers, half, prm, options: SolverOptions):
    """:func:`e2eplan.opt.kernels.plan_batch` over the B rows of x (B, 4N−3), solved in place
    (over threads: :func:`~e2eplan.opt.rows.run_rows`) → T (B, N), c (B, 6N, 3), cost, energy
    (B,), iterations, status (B,) int64, max violation (B,)."""
    from e2eplan.opt import kernels

    B = x.shape[0]
    T, c = np.empty((B, pieces)), np.empty((B, 6 * pieces, 3))
    cost, energy, viol = np.empty(B), np.empty(B), np.empty(B)
    iters, evals, status = (np.empty(B, dtype=np.int64) for _ in range(3))
    run_rows(kernels.plan_batch, B, x, warm, pieces, head, tail, centers, half, prm,
             float(options.init_speed), float(options.init_duration_min), T, c, cost, energy,
             iters, evals, status, viol)
    return T, c, cost, energy, iters, status, viol


def plan_in_cubes(head, tail, centers, half, limits: Limits | None = None, *,
                  rho: float = DEFAULT_RHO, options: SolverOptions | None = None,
                  pieces: int = 4, init=None) -> PlanResult:
    """One corridor problem: head (3, 3) rows p, v, a; tail (3, 3) (None: the last cube's
    centre at rest — pass the local goal as the expert does); centers (Nλ, 3); half (Nλ,) cube
    half sides or (Nλ, 3) box half extents (> 0); ``init`` = (q0 (N−1, 3), T0 (N,)) replaces
    the warm start. → :class:`PlanResult` (numba path, one core)."""
    limits = Limits() if limits is None else limits
    options = SolverOptions() if options is None else options
    validate_options(limits, options, rho)
    as_batch = lambda a, name: None if a is None else as_float_array(a, name)[None]  # noqa: E731
    head_b, tail_b, centers_b, half_b, lam = prepare_batch(
        as_batch(head, "head"), as_batch(tail, "tail"), as_batch(centers, "centers"),
        as_batch(half, "half"), pieces, options, single=True)
    validate_options(limits, options, rho, lam)
    from e2eplan.opt import kernels

    kernels.ensure_fresh_cache()
    init = check_init(init, 1, pieces, options, single=True)
    x = np.empty(4 * pieces - 3) if init is None else pack_x(init[0], init[1], options)[0]
    # the batch kernel on a batch of one (x[None] a view: x is solved in place)
    T, c, cost, energy, iters, status, viol = _plan_rows(
        x[None], init is None, pieces, head_b, tail_b, centers_b, half_b,
        pack_params(limits, options, rho, lam), options)
    T, c = T[0], c[0]
    f, e, v, it, st = float(cost[0]), float(energy[0]), float(viol[0]), int(iters[0]), int(status[0])
    return PlanResult(q=x[:3 * (pieces - 1)].reshape(pieces - 1, 3), T=T,
                      coeffs=c.reshape(pieces, 6, 3), cost=f, energy=e,
                      converged=st in CONVERGED_STATUSES, iterations=it, max_violation=v,
                      feasible=v <= options.feasibility_tol, status=st)



def polish_batch(x, head, tail, centers, half, limits: Limits | None = None, *,
                 rho: float = DEFAULT_RHO, options: SolverOptions | None = None, pieces: int = 4,
                 steps: int = 8, grad_tol: float = 1e-10, damping: float = 1e-9):
    """Damped Newton (:mod:`e2eplan.opt.newton`) from x (B, 4N−3) on B corridor problems, in
    parallel: → (x (B, 4N−3), H (B, 4N−3, 4N−3) the Hessian at x, cost (B,), energy (B,),
    grad_norm (B,) = ‖∇J‖∞ at x, steps (B,) taken, status (B,)). Inputs as
    :func:`plan_in_cubes_batch` (tail required); nothing is modified in place."""
    from e2eplan.opt import kernels

    limits = Limits() if limits is None else limits
    options = SolverOptions() if options is None else options
    head, tail, centers, half, lam = prepare_batch(head, tail, centers, half, pieces, options)
    validate_options(limits, options, rho, lam)
    kernels.ensure_fresh_cache()
    x = np.array(x, dtype=np.float64, order="C", copy=True)
    B, n = x.shape
    if n != 4 * pieces - 3 or B != centers.shape[0]:
        raise PlanInputError(f"x must be ({centers.shape[0]}, {4 * pieces - 3}), got {x.shape}")
    H = np.empty((B, n, n))
    cost, energy, gnorm = np.empty(B), np.empty(B), np.empty(B)
    taken, status = np.empty(B, dtype=np.int64), np.empty(B, dtype=np.int64)
    run_rows(kernels.polish_batch, B, x, pieces, head, tail, centers, half,
             pack_params(limits, options, rho, lam), int(steps), float(grad_tol), float(damping),
             H, cost, energy, taken, gnorm, status)
    return x, H, cost, energy, gnorm, taken, status
