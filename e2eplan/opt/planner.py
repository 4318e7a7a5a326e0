"""Plan a MINCO trajectory inside a chain of cubes: ``plan_in_cubes`` and its batched form.

The heavy lifting is in :mod:`e2eplan.opt.kernels` (numba, compiled on the first call and
cached on disk): the warm start (waypoints at the cube centres, durations from path length /
``init_speed``; :func:`warm_start` is its numpy twin), the solve and the dense check run in one
compiled call per problem or per batch; this module validates shapes and options and packs
the results. Everything is float64 numpy in and out. The torch batched path (GPU-capable) is
:func:`e2eplan.opt.solver_torch.solve_torch`, reachable here with ``backend="torch"``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from e2eplan.opt.constants import (CONVERGED_COST, CONVERGED_GRAD,  # noqa: F401
                                    CONVERGED_STATUSES, NOT_FINITE, STATUS_NAMES)
from e2eplan.opt.config import DEFAULT_RHO, Limits, SolverOptions
from e2eplan.opt.errors import PlanInputError
from e2eplan.traj import timemap
from e2eplan.traj.flatness import GRAVITY


@dataclass
class PlanResult:
    """One optimised trajectory (float64 numpy)."""

    q: np.ndarray
    """(N−1, 3) waypoints."""
    T: np.ndarray
    """(N,) piece durations, s."""
    coeffs: np.ndarray
    """(N, 6, 3) coefficients, ascending in local time."""
    cost: float
    """Objective J = energy + ρΣT + penalties (inf when the solve failed on bad input)."""
    energy: float
    """∫‖jerk‖² dt."""
    converged: bool
    """The solver stopped at a stationary point within its tolerances, with finite values."""
    iterations: int
    """Solver iterations."""
    max_violation: float
    """Largest violation of the cubes or limits at the dense check, ≥ 0 (m, m/s, m/s²)."""
    feasible: bool
    """max_violation ≤ options.feasibility_tol (the corridor was honoured)."""
    status: int
    """Solver status code, see :data:`STATUS_NAMES`."""

    @property
    def ok(self) -> bool:
        """Converged and feasible: the trajectory may be flown."""
        return bool(self.converged and self.feasible)


@dataclass
class BatchPlanResult:
    """B optimised trajectories: the fields of :class:`PlanResult` with a leading batch axis."""

    q: np.ndarray
    """(B, N−1, 3) waypoints."""
    T: np.ndarray
    """(B, N) piece durations, s."""
    coeffs: np.ndarray
    """(B, N, 6, 3) coefficients."""
    cost: np.ndarray
    """(B,) objective J."""
    energy: np.ndarray
    """(B,) ∫‖jerk‖² dt."""
    converged: np.ndarray
    """(B,) bool."""
    iterations: np.ndarray
    """(B,) int."""
    max_violation: np.ndarray
    """(B,) largest dense-check violation, ≥ 0."""
    feasible: np.ndarray
    """(B,) bool, max_violation ≤ options.feasibility_tol."""
    status: np.ndarray
    """(B,) int solver status code."""

    @property
    def ok(self) -> np.ndarray:
        """(B,) converged and feasible."""
        return self.converged & self.feasible

    def __len__(self) -> int:
        return int(self.T.shape[0])

    def item(self, b: int) -> PlanResult:
        """The b-th problem as a :class:`PlanResult`."""
        return PlanResult(q=self.q[b], T=self.T[b], coeffs=self.coeffs[b],
                          cost=float(self.cost[b]), energy=float(self.energy[b]),
                          converged=bool(self.converged[b]), iterations=int(self.iterations[b]),
                          max_violation=float(self.max_violation[b]),
                          feasible=bool(self.feasible[b]), status=int(self.status[b]))


def pack_params(limits: Limits, options: SolverOptions, rho: float, lam: int):
    """Limits, options, ρ, λ → the kernels' :class:`~e2eplan.opt.kernels.KernelParams`."""
    from e2eplan.opt.kernels import KernelParams

    return KernelParams(
        rho=float(rho), duration_floor=float(options.duration_floor),
        v_max=float(limits.v_max), a_max=float(limits.a_max),
        thrust_min=float(limits.thrust_min), thrust_max=float(limits.thrust_max),
        cos_tilt=math.cos(math.radians(limits.tilt_max_deg)), g=GRAVITY,
        w_cube=float(options.weight_cube), w_speed=float(options.weight_speed),
        w_acc=float(options.weight_acc), w_thrust=float(options.weight_thrust),
        w_tilt=float(options.weight_tilt), w_tie=float(options.weight_tie),
        cube_margin=float(options.cube_margin),
        mu_cube=float(options.smoothing_cube), mu_dyn=float(options.smoothing_dyn),
        lam=int(lam), limit_samples=int(options.limit_samples),
        max_iterations=int(options.max_iterations), memory=int(options.memory),
        grad_tol=float(options.grad_tol), rel_cost_tol=float(options.rel_cost_tol),
        past=int(options.past), max_linesearch=int(options.max_linesearch),
        check_samples=int(options.check_samples))


def validate_options(limits: Limits, options: SolverOptions, rho: float) -> None:
    """Raise :class:`PlanInputError` on settings the solver cannot use."""
    checks = [
        (limits.v_max > 0 and limits.a_max > 0, "v_max and a_max must be > 0"),
        (0 <= limits.thrust_min < limits.thrust_max, "need 0 <= thrust_min < thrust_max"),
        (0 < limits.tilt_max_deg <= 180, "tilt_max_deg must be in (0, 180]"),
        (rho >= 0 and math.isfinite(rho), f"rho must be finite and >= 0, got {rho}"),
        (options.duration_floor > 0, "duration_floor must be > 0"),
        (options.init_duration_min > options.duration_floor,
         "init_duration_min must exceed duration_floor"),
        (options.init_speed > 0, "init_speed must be > 0"),
        (options.smoothing_cube > 0 and options.smoothing_dyn > 0, "smoothing must be > 0"),
        (options.limit_samples >= 1 and options.check_samples >= 1, "samples must be >= 1"),
        (options.memory >= 1 and options.past >= 1, "memory and past must be >= 1"),
        (options.max_iterations >= 0 and options.max_linesearch >= 1,
         "max_iterations must be >= 0 and max_linesearch >= 1"),
    ]
    for ok, msg in checks:
        if not ok:
            raise PlanInputError(msg)


def prepare_batch(head, tail, centers, half, pieces: int):
    """Validate and normalise a batch → (head, tail (B, 3, 3), centers, half (B, M, 3), λ).

    ``tail`` None means (last cube centre, 0, 0), the learned planner's convention."""
    centers = np.ascontiguousarray(centers, dtype=np.float64)
    if centers.ndim != 3 or centers.shape[2] != 3:
        raise PlanInputError(f"centers must be (B, N*lam, 3), got {centers.shape}")
    B, M, _ = centers.shape
    if pieces < 1 or M == 0 or M % pieces:
        raise PlanInputError(f"{M} cubes do not split into {pieces} pieces")
    lam = M // pieces
    head = np.ascontiguousarray(head, dtype=np.float64)
    if head.shape != (B, 3, 3):
        raise PlanInputError(f"head must be ({B}, 3, 3) rows p, v, a, got {head.shape}")
    if tail is None:
        tail = np.zeros((B, 3, 3))
        tail[:, 0] = centers[:, -1]
    tail = np.ascontiguousarray(tail, dtype=np.float64)
    if tail.shape != (B, 3, 3):
        raise PlanInputError(f"tail must be ({B}, 3, 3) rows p, v, a, got {tail.shape}")
    half = np.asarray(half, dtype=np.float64)
    if half.shape == (B, M):
        half = np.repeat(half[:, :, None], 3, axis=2)
    if half.shape != (B, M, 3):
        raise PlanInputError(f"half must be ({B}, {M}) or ({B}, {M}, 3), got {half.shape}")
    return head, tail, centers, np.ascontiguousarray(half), lam


def warm_start(head, tail, centers, pieces: int, options: SolverOptions):
    """(B, 3, 3), (B, 3, 3), (B, M, 3) → (q0 (B, N−1, 3), T0 (B, N)): waypoints at the centres
    of the last cube of each piece; T_i = length of the polyline head → centres → tail over
    piece i, divided by init_speed (at least init_duration_min)."""
    B, M, _ = centers.shape
    lam = M // pieces
    q0 = centers[:, lam - 1:M - 1:lam].copy()
    nodes = np.concatenate([head[:, :1, :], centers[:, :-1], tail[:, :1, :]], axis=1)
    seg = np.linalg.norm(np.diff(nodes, axis=1), axis=-1)  # (B, M)
    length = seg.reshape(B, pieces, lam).sum(-1)
    T0 = np.maximum(length / options.init_speed, options.init_duration_min)
    return q0, np.where(np.isfinite(T0), T0, options.init_duration_min)


def _init(init, B, pieces, options):
    """Validate a caller's start (q0 (B, N−1, 3), T0 (B, N)); None passes through."""
    if init is None:
        return None
    q0 = np.asarray(init[0], dtype=np.float64).reshape(B, pieces - 1, 3)
    T0 = np.asarray(init[1], dtype=np.float64).reshape(B, pieces)
    return q0, np.maximum(T0, options.init_duration_min)


def _pack_x(q, T, options):
    tau = timemap.T_to_tau(T - options.duration_floor)
    return np.ascontiguousarray(np.concatenate([q.reshape(q.shape[0], -1), tau], axis=1))


def plan_in_cubes_batch(head, tail, centers, half, limits: Limits | None = None, *,
                        rho: float = DEFAULT_RHO, options: SolverOptions | None = None,
                        pieces: int = 4, backend: str = "numba", device=None,
                        init=None) -> BatchPlanResult:
    """B corridor problems at once.

    head (B, 3, 3) rows p, v, a; tail (B, 3, 3) (None: last cube centre at rest);
    centers (B, Nλ, 3); half (B, Nλ) cube half sides or (B, Nλ, 3) box half extents.
    backend "numba" (CPU, parallel over problems) or "torch" (batched modified Newton, on
    ``device``; see :mod:`e2eplan.opt.solver_torch`). ``init`` = (q0 (B, N−1, 3), T0 (B, N))
    replaces the warm start. A failed solve is flagged (converged False, cost inf when the
    input was not finite), never NaN."""
    limits = Limits() if limits is None else limits
    options = SolverOptions() if options is None else options
    validate_options(limits, options, rho)
    head, tail, centers, half, lam = prepare_batch(head, tail, centers, half, pieces)
    if backend == "torch":
        from e2eplan.opt.solver_torch import solve_torch_numpy

        return solve_torch_numpy(head, tail, centers, half, limits, rho, options, pieces,
                                 device=device, init=_init(init, centers.shape[0], pieces,
                                                           options))
    if backend != "numba":
        raise PlanInputError(f"backend must be 'numba' or 'torch', got {backend!r}")
    from e2eplan.opt import kernels

    kernels.ensure_fresh_cache()
    B = centers.shape[0]
    init = _init(init, B, pieces, options)
    if init is None:
        x = np.empty((B, 4 * pieces - 3))
    else:
        x = _pack_x(init[0], init[1], options)
    prm = pack_params(limits, options, rho, lam)
    T = np.empty((B, pieces))
    c = np.empty((B, 6 * pieces, 3))
    cost = np.empty(B)
    energy = np.empty(B)
    iters = np.empty(B, dtype=np.int64)
    evals = np.empty(B, dtype=np.int64)
    status = np.empty(B, dtype=np.int64)
    viol = np.empty(B)
    run = kernels.plan_batch if B > kernels.SERIAL_BATCH_MAX else kernels.plan_batch_serial
    run(x, init is None, pieces, head, tail, centers, half, prm, float(options.init_speed),
        float(options.init_duration_min), T, c, cost, energy, iters, evals, status, viol)
    return BatchPlanResult(q=x[:, :3 * (pieces - 1)].reshape(B, pieces - 1, 3), T=T,
                           coeffs=c.reshape(B, pieces, 6, 3), cost=cost, energy=energy,
                           converged=(status == CONVERGED_GRAD) | (status == CONVERGED_COST),
                           iterations=iters, max_violation=viol,
                           feasible=viol <= options.feasibility_tol, status=status)


def _finish(x, x0, T, c, cost, energy, iters, status, viol, pieces, options):
    """Pack kernel outputs; failed (non-finite) problems get finite placeholders."""
    B = x.shape[0]
    bad = status == NOT_FINITE
    if bad.any():
        x[bad] = np.where(np.isfinite(x0[bad]), x0[bad], 0.0)
        T[bad] = options.duration_floor + timemap.tau_to_T(x[bad, 3 * (pieces - 1):])
        c[bad] = 0.0
    q = x[:, :3 * (pieces - 1)].reshape(B, pieces - 1, 3)
    converged = np.isin(status, CONVERGED_STATUSES)
    return BatchPlanResult(q=q, T=T, coeffs=c.reshape(B, pieces, 6, 3), cost=cost,
                           energy=energy, converged=converged, iterations=iters,
                           max_violation=viol, feasible=viol <= options.feasibility_tol,
                           status=status)


def plan_in_cubes(head, tail, centers, half, limits: Limits | None = None, *,
                  rho: float = DEFAULT_RHO, options: SolverOptions | None = None,
                  pieces: int = 4, init=None) -> PlanResult:
    """One corridor problem: head (3, 3) rows p, v, a; tail (3, 3) (None: the last cube's
    centre at rest — pass the local goal as the expert does); centers (Nλ, 3); half (Nλ,) cube
    half sides or (Nλ, 3) box half extents. → :class:`PlanResult` (numba path, one core)."""
    limits = Limits() if limits is None else limits
    options = SolverOptions() if options is None else options
    validate_options(limits, options, rho)
    centers = np.asarray(centers, dtype=np.float64)
    half = np.asarray(half, dtype=np.float64)
    if centers.ndim != 2:
        raise PlanInputError(f"centers must be (N*lam, 3), got {centers.shape}")
    head_b, tail_b, centers_b, half_b, lam = prepare_batch(
        np.asarray(head, dtype=np.float64)[None], None if tail is None else
        np.asarray(tail, dtype=np.float64)[None], centers[None], half[None], pieces)
    from e2eplan.opt import kernels

    kernels.ensure_fresh_cache()
    init = _init(init, 1, pieces, options)
    x = np.empty(4 * pieces - 3) if init is None else _pack_x(init[0], init[1], options)[0]
    T = np.empty(pieces)
    c = np.empty((6 * pieces, 3))
    f, e, it, _, st, v = kernels.plan_one(x, init is None, pieces, head_b[0], tail_b[0],
                                          centers_b[0], half_b[0],
                                          pack_params(limits, options, rho, lam),
                                          float(options.init_speed),
                                          float(options.init_duration_min), T, c)
    return PlanResult(q=x[:3 * (pieces - 1)].reshape(pieces - 1, 3), T=T,
                      coeffs=c.reshape(pieces, 6, 3), cost=f, energy=e,
                      converged=st in CONVERGED_STATUSES, iterations=it, max_violation=v,
                      feasible=v <= options.feasibility_tol, status=st)
