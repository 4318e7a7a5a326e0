"""The corridor objective in plain numpy: the readable reference of the numba and torch paths.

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
"""

from __future__ import annotations

import numpy as np

from e2eplan.opt import penalties
from e2eplan.opt.config import Limits, SolverOptions
from e2eplan.opt.penalties import NUMPY_OPS
from e2eplan.traj import minco, poly, timemap


def smoothed_l1(x: np.ndarray, mu: float) -> np.ndarray:
    """GCOPTER's smoothed L1 (:func:`e2eplan.opt.penalties.smoothed_l1`), value only."""
    return penalties.smoothed_l1(np.asarray(x, dtype=float), mu, NUMPY_OPS)[0]


def durations(tau: np.ndarray, options: SolverOptions) -> np.ndarray:
    """τ (N,) → T (N,) = duration_floor + T(τ)."""
    return options.duration_floor + timemap.tau_to_T(tau)


def limit_violations(vel: np.ndarray, acc: np.ndarray, limits: Limits) -> dict[str, np.ndarray]:
    """vel, acc (..., 3) → violations (...,) by kind (:func:`e2eplan.opt.dense.limit_violations`
    in numpy): speed, acc, thrust_max, thrust_min, tilt (≤ 0 when satisfied)."""
    from e2eplan.opt.dense import limit_violations as body

    return body(np.asarray(vel, dtype=float), np.asarray(acc, dtype=float), limits, NUMPY_OPS)


def constraint_points(coeffs: np.ndarray, T: np.ndarray, lam: int) -> np.ndarray:
    """coeffs (N, 6, 3), T (N,) → (Nλ, 3) positions at t = (j/λ)·T_i, j = 1..λ."""
    return poly.sample_pieces(coeffs, T, poly.piece_fractions(lam)).reshape(-1, 3)


def cost_terms(q, tau, head, tail, centers, half, limits: Limits, rho: float,
               options: SolverOptions, pieces: int) -> dict[str, float]:
    """The terms of J: ``energy``, ``time``, ``cube``, ``between``, ``limits``, ``tie``."""
    half = np.asarray(half, dtype=float)
    centers = np.asarray(centers, dtype=float)
    if half.ndim == 1:
        half = np.repeat(half[:, None], 3, axis=1)
    lam = centers.shape[0] // pieces
    T = durations(tau, options)
    coeffs = minco.coefficients(head, tail, q, T)
    s = poly.piece_fractions(options.limit_samples)
    sampled = [poly.sample_pieces(coeffs, T, s, d)[None] for d in range(3)]
    pen = penalties.corridor_penalties(*sampled, np.asarray(head, dtype=float)[None, 0],
                                       centers[None], half[None], limits, options, lam,
                                       NUMPY_OPS)
    tie = np.asarray(q) - centers[lam - 1:pieces * lam - 1:lam]
    return {"energy": minco.energy(coeffs, T), "time": rho * float(T.sum()),
            **{k: float(v[0]) for k, v in pen.items()},
            "tie": options.weight_tie * float((tie ** 2).sum())}


def total_cost(q, tau, head, tail, centers, half, limits: Limits, rho: float,
               options: SolverOptions, pieces: int) -> float:
    """q (N−1, 3), τ (N,), head, tail (3, 3), centers (Nλ, 3), half (Nλ,) or (Nλ, 3) → J."""
    return float(sum(cost_terms(q, tau, head, tail, centers, half, limits, rho, options,
                                pieces).values()))


def dense_violations(coeffs, T, head, centers, half, limits: Limits,
                     samples: int) -> dict[str, float]:
    """The dense check of one solution, by kind (largest violation, 0 when none):
    ``samples`` + 1 samples per piece, the rule of :func:`e2eplan.opt.dense.dense_terms`."""
    from e2eplan.opt.dense import dense_terms

    coeffs = np.asarray(coeffs, dtype=float)
    T = np.asarray(T, dtype=float)
    centers = np.asarray(centers, dtype=float)
    half = np.asarray(half, dtype=float)
    if half.ndim == 1:
        half = np.repeat(half[:, None], 3, axis=1)
    lam = centers.shape[0] // T.shape[0]
    s = np.arange(samples + 1) / samples
    pos, vel, acc = (poly.sample_pieces(coeffs, T, s, d)[None] for d in range(3))
    out = dense_terms(pos, vel, acc, np.asarray(head, dtype=float)[None, 0], centers[None],
                      half[None], limits, lam, NUMPY_OPS)
    return {k: float(v[0]) for k, v in out.items()}
