"""The corridor problem shared by every solver: validation, packing, the warm start, results.

Both the numba path (:mod:`e2eplan.opt.planner`) and the torch path
(:mod:`e2eplan.opt.solver_torch`) build on this module, which imports neither. The decision
vector x (B, 4N − 3) = [q (N−1, 3) row-major, τ (N,)], T = duration_floor + T(τ), is packed
here only (:func:`pack_x`, :func:`unpack_x`; the torch twins are
:func:`e2eplan.opt.objective_torch.split_x` / ``join_x``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from e2eplan.opt.config import Limits, SolverOptions, penalty_limits
from e2eplan.opt.constants import CONVERGED_STATUSES, NOT_FINITE, STATUS_NAMES  # noqa: F401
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

    pen = penalty_limits(limits, options)
    return KernelParams(
        rho=float(rho), duration_floor=float(options.duration_floor),
        v_max=float(limits.v_max), a_max=float(limits.a_max),
        thrust_min=float(limits.thrust_min), thrust_max=float(limits.thrust_max),
        cos_tilt=math.cos(math.radians(limits.tilt_max_deg)),
        pen_v_max=float(pen.v_max), pen_a_max=float(pen.a_max),
        pen_thrust_min=float(pen.thrust_min), pen_thrust_max=float(pen.thrust_max),
        pen_cos_tilt=math.cos(math.radians(pen.tilt_max_deg)), g=GRAVITY,
        w_cube=float(options.weight_cube), w_between=float(options.weight_between),
        w_speed=float(options.weight_speed),
        w_acc=float(options.weight_acc), w_thrust=float(options.weight_thrust),
        w_tilt=float(options.weight_tilt), w_tie=float(options.weight_tie),
        cube_margin=float(options.cube_margin),
        mu_cube=float(options.smoothing_cube), mu_dyn=float(options.smoothing_dyn),
        lam=int(lam), limit_samples=int(options.limit_samples),
        max_iterations=int(options.max_iterations), memory=int(options.memory),
        grad_tol=float(options.grad_tol), rel_cost_tol=float(options.rel_cost_tol),
        past=int(options.past), max_linesearch=int(options.max_linesearch),
        check_samples=int(options.check_samples))


def validate_options(limits: Limits, options: SolverOptions, rho: float,
                     lam: int | None = None) -> None:
    """Raise :class:`PlanInputError` on settings the solver cannot use (``lam``: also check
    that limit_samples is a multiple of it)."""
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
        (min(options.weight_cube, options.weight_between, options.weight_speed,
             options.weight_acc, options.weight_thrust, options.weight_tilt,
             options.weight_tie) >= 0, "penalty weights must be >= 0"),
        (options.cube_margin >= 0, "cube_margin must be >= 0"),
        (0 <= options.limit_margin < 1, "limit_margin must be in [0, 1)"),
    ]
    if lam is not None:
        checks.append((options.limit_samples % lam == 0,
                       f"limit_samples ({options.limit_samples}) must be a multiple of lam "
                       f"({lam}), the constraint points per piece"))
    for ok, msg in checks:
        if not ok:
            raise PlanInputError(msg)


def as_float_array(a, name: str) -> np.ndarray:
    """``a`` as a float64 array, or :class:`PlanInputError` naming ``name`` (strings, ragged
    lists, objects)."""
    try:
        return np.asarray(a, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise PlanInputError(f"{name} must be an array of numbers: {exc}") from None


def check_halves(half: np.ndarray, options: SolverOptions, what: str = "half") -> None:
    """Refuse cube half sides that are ≤ cube_margin (≤ 0 without a margin); NaN or inf pass
    (a non-finite problem is flagged by the solver, never raised)."""
    finite = np.isfinite(half)
    bad = finite & (half <= options.cube_margin)
    if bad.any():
        worst = float(half[bad].min())
        need = "> 0" if options.cube_margin == 0 else f"> cube_margin = {options.cube_margin}"
        raise PlanInputError(f"{what}: cube half sides must be {need}, found {worst:g} "
                             f"({int(bad.sum())} entries)")


def prepare_batch(head, tail, centers, half, pieces: int, options: SolverOptions | None = None,
                  single: bool = False):
    """Validate and normalise a batch → (head, tail (B, 3, 3), centers, half (B, M, 3), λ).

    ``tail`` None means (last cube centre, 0, 0), the learned planner's convention. With
    ``single`` the messages quote the shapes of one problem (``plan_in_cubes``)."""
    centers = as_float_array(centers, "centers")
    B = centers.shape[0] if centers.ndim == 3 else 1
    shape = (lambda *s: str(tuple(s[1:]))) if single else (lambda *s: str(tuple(s)))
    found = (lambda a: str(a.shape[1:])) if single else (lambda a: str(a.shape))
    if centers.ndim != 3 or centers.shape[2] != 3:
        want = "(N*lam, 3)" if single else "(B, N*lam, 3)"
        raise PlanInputError(f"centers must be {want}, got {found(centers)}")
    B, M, _ = centers.shape
    if pieces < 1 or M == 0 or M % pieces:
        raise PlanInputError(f"{M} cubes do not split into {pieces} pieces")
    lam = M // pieces
    head = as_float_array(head, "head")
    if head.shape != (B, 3, 3):
        raise PlanInputError(f"head must be {shape(B, 3, 3)} rows p, v, a, got {found(head)}")
    if tail is None:
        tail = np.zeros((B, 3, 3))
        tail[:, 0] = centers[:, -1]
    tail = as_float_array(tail, "tail")
    if tail.shape != (B, 3, 3):
        raise PlanInputError(f"tail must be {shape(B, 3, 3)} rows p, v, a, got {found(tail)}")
    half = as_float_array(half, "half")
    if half.shape == (B, M):
        half = np.repeat(half[:, :, None], 3, axis=2)
    if half.shape != (B, M, 3):
        raise PlanInputError(f"half must be {shape(B, M)} or {shape(B, M, 3)}, "
                             f"got {found(half)}")
    check_halves(half, SolverOptions() if options is None else options)
    return (np.ascontiguousarray(head), np.ascontiguousarray(tail),
            np.ascontiguousarray(centers), np.ascontiguousarray(half), lam)


def warm_start(head, tail, centers, pieces: int, options: SolverOptions, ops=None):
    """(B, 3, 3), (B, 3, 3), (B, M, 3) → (q0 (B, N−1, 3), T0 (B, N)): waypoints at the centres
    of the last cube of each piece; T_i = length of the polyline head → centres → tail over
    piece i, divided by init_speed (at least init_duration_min, that where not finite).
    numpy, or torch with ``ops`` = :func:`~e2eplan.ops.torch_ops` (on the
    inputs' device); the kernels' twin is :func:`e2eplan.opt.kernels.warm_start_x`."""
    from e2eplan.ops import NUMPY_OPS

    ops = NUMPY_OPS if ops is None else ops
    B, M, _ = centers.shape
    lam = M // pieces
    q0 = 1.0 * centers[:, lam - 1:M - 1:lam]
    nodes = ops.cat([head[:, :1, :], centers[:, :-1], tail[:, :1, :]], 1)
    d = nodes[:, 1:] - nodes[:, :-1]
    length = ops.sqrt((d * d).sum(-1)).reshape(B, pieces, lam).sum(-1)
    T0 = ops.clip(length / options.init_speed, options.init_duration_min, math.inf)
    return q0, ops.where(abs(T0) < math.inf, T0, options.init_duration_min)


def check_init(init, B: int, pieces: int, options: SolverOptions, single: bool = False):
    """Validate a caller's start ``init`` = (q0 (B, N−1, 3), T0 (B, N)) (without the batch
    axis when ``single``) → (q0, T0) batched, T0 ≥ init_duration_min; None passes through."""
    if init is None:
        return None
    try:
        q0, T0 = init
    except (TypeError, ValueError):
        raise PlanInputError("init must be a pair (q0, T0)") from None
    q0 = as_float_array(q0, "init q0")
    T0 = as_float_array(T0, "init T0")
    want_q = (pieces - 1, 3) if single else (B, pieces - 1, 3)
    want_T = (pieces,) if single else (B, pieces)
    if q0.shape != want_q or T0.shape != want_T:
        raise PlanInputError(f"init must be (q0 {want_q}, T0 {want_T}), got "
                             f"(q0 {q0.shape}, T0 {T0.shape})")
    q0 = q0.reshape(B, pieces - 1, 3)
    T0 = T0.reshape(B, pieces)
    return q0, np.maximum(T0, options.init_duration_min)


def pack_x(q: np.ndarray, T: np.ndarray, options: SolverOptions) -> np.ndarray:
    """(q (B, N−1, 3), T (B, N)) → x (B, 4N−3) = [q, τ(T − duration_floor)], contiguous;
    T at the floor or below maps to a τ just above it (non-finite entries stay)."""
    tau = timemap.T_to_tau(np.maximum(np.asarray(T, dtype=float) - options.duration_floor, 1e-9))
    x = np.concatenate([np.asarray(q, dtype=float).reshape(q.shape[0], -1), tau], axis=1)
    return np.ascontiguousarray(x)


def unpack_x(x: np.ndarray, pieces: int, options: SolverOptions):
    """x (B, 4N−3) → (q (B, N−1, 3), T (B, N))."""
    nq = 3 * (pieces - 1)
    return (x[:, :nq].reshape(x.shape[0], pieces - 1, 3),
            options.duration_floor + timemap.tau_to_T(x[:, nq:]))


def finish(x, x0, T, c, cost, energy, iters, status, viol, pieces, options) -> "BatchPlanResult":
    """Pack solver outputs (numpy, batched); failed (non-finite) problems get finite
    placeholders: the finite part of the start x0, T from it, zero coefficients."""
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
