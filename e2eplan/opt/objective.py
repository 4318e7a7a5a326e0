"""The corridor objective, written once: batched, numpy or torch (the readable reference of the
numba kernels and the function the differentiable layer differentiates).

J(q, τ) = ∫‖jerk‖² + ρ ΣT
        + w_cube Σ_{constraint points k} P(p_k; cube k)
        + w_between Σ_{between-points samples s} P(p_s; cube of the nearer point)
        + Σ_{penalty samples} [w_v ℓ(‖v‖ − v_max) + w_a ℓ(‖a‖ − a_max)
                               + w_f (ℓ(‖f‖ − f_max) + ℓ(f_min − ‖f‖)) + w_θ ℓ(cos θ_max ‖f‖ − f_z)]
        + w_tie Σ_i ‖q_i − c_{(i+1)λ−1}‖²,

P(p; c, h) = Σ_axes ℓ(p − c − h̃) + ℓ(c − p − h̃), h̃ = h − cube_margin, T = duration_floor + T(τ),
f = a + g e_z, ℓ the smoothed L1 of width μ, ‖·‖ the smooth norm √(·+ε) (each term one function
of :mod:`e2eplan.opt.penalties`). The penalty samples are t = (j/K)·T_i, j = 1..K (K =
limit_samples, a multiple of λ); constraint point k = iλ + m − 1 is the sample j = (K/λ)·m;
the samples between two points belong to the cube of the nearer one (both at the midpoint;
before the first point, to cube 0 when the start lies in it).

The batched bodies (``*_batch``, :func:`cost_x`, :func:`split_x`, :func:`join_x`,
:func:`durations`) take B problems of one array library and pick its :class:`Backend` from the
inputs: numpy (MINCO by the banded solve of :mod:`e2eplan.traj.minco`, one problem at a time)
or torch (:mod:`e2eplan.traj.minco_torch`: float32 or float64, on the inputs' device,
differentiable in x = (q, τ) and φ = (centers, half, head, tail); every piece is C², so
Hessians by ``torch.func`` exist). The single-problem numpy entry points (:func:`cost_terms`,
:func:`total_cost`, :func:`constraint_points`, :func:`dense_violations`) and the torch ones
(:mod:`e2eplan.opt.objective_torch`) call these bodies.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from e2eplan.ops import NUMPY_OPS, Ops, ops_of, torch_ops
from e2eplan.opt import penalties
from e2eplan.opt.config import DEFAULT_RHO, Limits, SolverOptions
from e2eplan.opt.errors import PlanInputError
from e2eplan.traj import minco, poly, timemap


# ---------------------------------------------------------------------------- backends


@dataclass(frozen=True)
class Backend:
    """An array library for the objective: its :class:`~e2eplan.ops.Ops` and the
    batched MINCO functions ``coefficients(head, tail (B, 3, 3), q (B, N−1, 3), T (B, N)) →
    (B, N, 6, 3)``, ``energy(coeffs, T) → (B,)``, ``sample_pieces(coeffs, T, fractions (S,),
    deriv) → (B, N, S, 3)`` and ``fractions(first, count, like) → (count − first + 1,)``
    j/count for j = first..count, of like's dtype and device."""

    ops: Ops
    coefficients: Callable[..., Any]
    energy: Callable[..., Any]
    sample_pieces: Callable[..., Any]
    fractions: Callable[..., Any]


NUMPY_BACKEND = Backend(
    ops=NUMPY_OPS,
    coefficients=lambda head, tail, q, T: np.stack(
        [minco.coefficients(*a) for a in zip(head, tail, q, T)]),
    energy=lambda coeffs, T: np.array([minco.energy(c, t) for c, t in zip(coeffs, T)]),
    sample_pieces=lambda coeffs, T, s, d: np.stack(
        [poly.sample_pieces(c, t, s, d) for c, t in zip(coeffs, T)]),
    fractions=lambda first, count, like: np.arange(first, count + 1) / count,
)

_TORCH_BACKEND: list = []


def backend_of(x) -> Backend:
    """The :class:`Backend` of an array's library (torch for a tensor, else numpy)."""
    ops = ops_of(x)
    if ops is NUMPY_OPS:
        return NUMPY_BACKEND
    if not _TORCH_BACKEND:
        import torch

        from e2eplan.traj import minco_torch

        _TORCH_BACKEND.append(Backend(
            ops=torch_ops(), coefficients=minco_torch.coefficients, energy=minco_torch.energy,
            sample_pieces=minco_torch.sample_pieces,
            fractions=lambda first, count, like: torch.arange(
                first, count + 1, dtype=like.dtype, device=like.device) / count))
    return _TORCH_BACKEND[0]


# ---------------------------------------------------------------------------- batched bodies


def smoothed_l1(x, mu: float):
    """GCOPTER's smoothed L1 (:func:`e2eplan.opt.penalties.smoothed_l1`), value only (numpy or
    torch)."""
    ops = ops_of(x)
    return penalties.smoothed_l1(np.asarray(x, dtype=float) if ops is NUMPY_OPS else x, mu,
                                 ops)[0]


def durations(tau, options: SolverOptions):
    """τ (..., N) → T (..., N) = duration_floor + T(τ) (:mod:`e2eplan.traj.timemap`)."""
    return options.duration_floor + timemap.tau_to_T(tau)


def expand_half(half):
    """(B, M) cube half sides or (B, M, 3) box half extents → (B, M, 3)."""
    return ops_of(half).broadcast_to(half[..., None], (*half.shape, 3)) if half.ndim == 2 else half


def constraint_points_batch(coeffs, T, lam: int):
    """coeffs (B, N, 6, 3), T (B, N) → the Nλ constraint points (B, Nλ, 3), t = (j/λ)·T_i."""
    be = backend_of(T)
    B, N = T.shape
    return be.sample_pieces(coeffs, T, be.fractions(1, lam, T), 0).reshape(B, N * lam, 3)


def cost_terms_batch(q, tau, head, tail, centers, half, limits: Limits | None = None,
                     rho: float = DEFAULT_RHO, options: SolverOptions | None = None,
                     pieces: int | None = None) -> dict:
    """The terms of J, each (B,): ``energy``, ``time`` (ρΣT), ``cube``, ``between``,
    ``limits``, ``tie``; q (B, N−1, 3), τ (B, N), head, tail (B, 3, 3), centers (B, Nλ, 3),
    half (B, Nλ) or (B, Nλ, 3). ``pieces`` (optional) must equal N."""
    limits = Limits() if limits is None else limits
    options = SolverOptions() if options is None else options
    be = backend_of(tau)
    n_pieces = tau.shape[-1]
    if pieces is not None and pieces != n_pieces:
        raise PlanInputError(f"pieces={pieces} but tau has {n_pieces} columns")
    M = centers.shape[1]
    if M % n_pieces or q.shape[1] != n_pieces - 1:
        raise PlanInputError(f"{M} cubes and q {tuple(q.shape)} do not fit {n_pieces} pieces")
    lam = M // n_pieces
    T = durations(tau, options)
    coeffs = be.coefficients(head, tail, q, T)
    s = be.fractions(1, options.limit_samples, T)
    sampled = [be.sample_pieces(coeffs, T, s, d) for d in range(3)]
    pen = penalties.corridor_penalties(*sampled, head[:, 0], centers, expand_half(half), limits,
                                       options, lam, be.ops)
    tie_err = q - centers[:, lam - 1:M - 1:lam]
    return {"energy": be.energy(coeffs, T), "time": rho * T.sum(-1), **pen,
            "tie": options.weight_tie * (tie_err * tie_err).sum((-1, -2))}


def total_cost_batch(q, tau, head, tail, centers, half, limits: Limits | None = None,
                     rho: float = DEFAULT_RHO, options: SolverOptions | None = None,
                     pieces: int | None = None):
    """J (B,): the sum of :func:`cost_terms_batch`."""
    return sum(cost_terms_batch(q, tau, head, tail, centers, half, limits, rho, options,
                                pieces).values())


def split_x(x, pieces: int):
    """x (B, 4N−3) = [q row-major, τ] → (q (B, N−1, 3), τ (B, N)) (the kernels' layout)."""
    nq = 3 * (pieces - 1)
    return x[:, :nq].reshape(x.shape[0], pieces - 1, 3), x[:, nq:]


def join_x(q, tau):
    """(q (B, N−1, 3), τ (B, N)) → x (B, 4N−3)."""
    return ops_of(tau).cat([q.reshape(q.shape[0], -1), tau], 1)


def cost_x(x, head, tail, centers, half, limits: Limits | None = None, rho: float = DEFAULT_RHO,
           options: SolverOptions | None = None):
    """J (B,) of the flat decision vector x (B, 4N−3)."""
    q, tau = split_x(x, (x.shape[1] + 3) // 4)
    return total_cost_batch(q, tau, head, tail, centers, half, limits, rho, options)


def dense_terms_batch(coeffs, T, head, centers, half, limits: Limits, samples: int) -> dict:
    """The dense check, by kind (B,) each (largest violation, 0 when none): ``samples`` + 1
    samples per piece, the rule of :func:`e2eplan.opt.dense.dense_terms`; coeffs (B, N, 6, 3),
    T (B, N), head (B, 3, 3), centers (B, Nλ, 3), half (B, Nλ) or (B, Nλ, 3)."""
    from e2eplan.opt.dense import dense_terms

    be = backend_of(T)
    s = be.fractions(0, samples, T)
    pos, vel, acc = (be.sample_pieces(coeffs, T, s, d) for d in range(3))
    lam = centers.shape[1] // T.shape[1]
    return dense_terms(pos, vel, acc, head[:, 0], centers, expand_half(half), limits, lam, be.ops)


# ---------------------------------------------------------------------------- numpy, one problem


def limit_violations(vel, acc, limits: Limits) -> dict:
    """vel, acc (..., 3) → violations (...,) by kind (:func:`e2eplan.opt.dense.limit_violations`
    in numpy): speed, acc, thrust_max, thrust_min, tilt (≤ 0 when satisfied)."""
    from e2eplan.opt.dense import limit_violations as body

    return body(np.asarray(vel, dtype=float), np.asarray(acc, dtype=float), limits, NUMPY_OPS)


def _one(*arrays):
    return tuple(np.asarray(a, dtype=float)[None] for a in arrays)


def constraint_points(coeffs: np.ndarray, T: np.ndarray, lam: int) -> np.ndarray:
    """coeffs (N, 6, 3), T (N,) → (Nλ, 3) positions at t = (j/λ)·T_i, j = 1..λ."""
    return constraint_points_batch(*_one(coeffs, T), lam)[0]


def cost_terms(q, tau, head, tail, centers, half, limits: Limits, rho: float,
               options: SolverOptions, pieces: int) -> dict[str, float]:
    """The terms of J for one problem (floats): ``energy``, ``time``, ``cube``, ``between``,
    ``limits``, ``tie``."""
    terms = cost_terms_batch(*_one(q, tau, head, tail, centers, half), limits, rho, options,
                             pieces)
    return {k: float(v[0]) for k, v in terms.items()}


def total_cost(q, tau, head, tail, centers, half, limits: Limits, rho: float,
               options: SolverOptions, pieces: int) -> float:
    """q (N−1, 3), τ (N,), head, tail (3, 3), centers (Nλ, 3), half (Nλ,) or (Nλ, 3) → J."""
    return float(sum(cost_terms(q, tau, head, tail, centers, half, limits, rho, options,
                                pieces).values()))


def dense_violations(coeffs, T, head, centers, half, limits: Limits,
                     samples: int) -> dict[str, float]:
    """The dense check of one solution, by kind (largest violation, 0 when none):
    ``samples`` + 1 samples per piece, the rule of :func:`e2eplan.opt.dense.dense_terms`."""
    out = dense_terms_batch(*_one(coeffs, T, head, centers, half), limits, samples)
    return {k: float(v[0]) for k, v in out.items()}
