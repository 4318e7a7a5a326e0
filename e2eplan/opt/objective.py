"""The corridor objective in plain numpy: the readable reference of the numba and torch paths.

J(q, τ) = ∫‖jerk‖² + ρ ΣT
        + w_cube Σ_{constraint points k, axes} [ℓ(p − c_k − h̃_k) + ℓ(c_k − p − h̃_k)]
        + Σ_{limit samples} [w_v ℓ(‖v‖ − v_max) + w_a ℓ(‖a‖ − a_max)
                             + w_f (ℓ(‖f‖ − f_max) + ℓ(f_min − ‖f‖)) + w_θ ℓ(cos θ_max ‖f‖ − f_z)]
        + w_tie Σ_i ‖q_i − c_{(i+1)λ−1}‖²,

with h̃ = h − cube_margin, T = duration_floor + T(τ), f = a + g e_z, ℓ the smoothed L1 of width μ, ‖·‖ the smooth norm
√(·+ε). Constraint point k = iλ + j − 1 sits at t = (j/λ)·T_i, j = 1..λ; limit samples at
t = (j/K)·T_i, j = 1..K.
"""

from __future__ import annotations

import math

import numpy as np

from e2eplan.opt.config import Limits, SolverOptions
from e2eplan.opt.constants import NORM_EPS
from e2eplan.traj import minco, poly, timemap
from e2eplan.traj.flatness import GRAVITY


def smoothed_l1(x: np.ndarray, mu: float) -> np.ndarray:
    """GCOPTER's smoothed L1, vectorised: 0 (x ≤ 0), (μ − x/2)(x/μ)³ (0 < x < μ), x − μ/2."""
    x = np.asarray(x, dtype=float)
    r = np.clip(x / mu, 0.0, 1.0)
    return np.where(x >= mu, x - 0.5 * mu, (mu - 0.5 * np.clip(x, 0.0, mu)) * r ** 3)


def smooth_norm(v: np.ndarray) -> np.ndarray:
    """(..., 3) → (...,) √(v·v + ε)."""
    return np.sqrt((np.asarray(v) ** 2).sum(-1) + NORM_EPS)


def durations(tau: np.ndarray, options: SolverOptions) -> np.ndarray:
    """τ (N,) → T (N,) = duration_floor + T(τ)."""
    return options.duration_floor + timemap.tau_to_T(tau)


def limit_violations(vel: np.ndarray, acc: np.ndarray, limits: Limits,
                     norm=smooth_norm) -> dict[str, np.ndarray]:
    """vel, acc (..., 3) → violations (...,) by kind: speed, acc, thrust_max, thrust_min, tilt
    (≤ 0 when satisfied; m/s or m/s²)."""
    f = np.array(acc, dtype=float, copy=True)
    f[..., 2] += GRAVITY
    fn = norm(f)
    return {
        "speed": norm(vel) - limits.v_max,
        "acc": norm(acc) - limits.a_max,
        "thrust_max": fn - limits.thrust_max,
        "thrust_min": limits.thrust_min - fn,
        "tilt": math.cos(math.radians(limits.tilt_max_deg)) * fn - f[..., 2],
    }


def constraint_points(coeffs: np.ndarray, T: np.ndarray, lam: int) -> np.ndarray:
    """coeffs (N, 6, 3), T (N,) → (Nλ, 3) positions at t = (j/λ)·T_i, j = 1..λ."""
    return poly.sample_pieces(coeffs, T, poly.piece_fractions(lam)).reshape(-1, 3)


def total_cost(q, tau, head, tail, centers, half, limits: Limits, rho: float,
               options: SolverOptions, pieces: int) -> float:
    """q (N−1, 3), τ (N,), head, tail (3, 3), centers (Nλ, 3), half (Nλ,) or (Nλ, 3) → J."""
    half = np.asarray(half, dtype=float)
    centers = np.asarray(centers, dtype=float)
    if half.ndim == 1:
        half = np.repeat(half[:, None], 3, axis=1)
    lam = centers.shape[0] // pieces
    T = durations(tau, options)
    coeffs = minco.coefficients(head, tail, q, T)
    cost = minco.energy(coeffs, T) + rho * T.sum()
    off = constraint_points(coeffs, T, lam) - centers
    half = half - options.cube_margin
    cost += options.weight_cube * (smoothed_l1(off - half, options.smoothing_cube).sum()
                                   + smoothed_l1(-off - half, options.smoothing_cube).sum())
    s = poly.piece_fractions(options.limit_samples)
    viol = limit_violations(poly.sample_pieces(coeffs, T, s, 1),
                            poly.sample_pieces(coeffs, T, s, 2), limits)
    weights = {"speed": options.weight_speed, "acc": options.weight_acc,
               "thrust_max": options.weight_thrust, "thrust_min": options.weight_thrust,
               "tilt": options.weight_tilt}
    for kind, v in viol.items():
        cost += weights[kind] * smoothed_l1(v, options.smoothing_dyn).sum()
    tie = np.asarray(q) - centers[lam - 1:pieces * lam - 1:lam]
    cost += options.weight_tie * (tie ** 2).sum()
    return float(cost)


def dense_violations(coeffs, T, head, centers, half, limits: Limits,
                     samples: int) -> dict[str, float]:
    """The dense check, by kind (largest violation, 0 when none): ``samples`` + 1 samples per
    piece; a sample between constraint points k and k+1 must lie in one of their two cubes
    (before the first point: in cube 0, skipped when the start is outside it); exact norms."""
    coeffs = np.asarray(coeffs, dtype=float)
    T = np.asarray(T, dtype=float)
    centers = np.asarray(centers, dtype=float)
    half = np.asarray(half, dtype=float)
    if half.ndim == 1:
        half = np.repeat(half[:, None], 3, axis=1)
    n_pieces = T.shape[0]
    M = centers.shape[0]
    lam = M // n_pieces
    s = np.arange(samples + 1) / samples
    pos = poly.sample_pieces(coeffs, T, s, 0)
    vel = poly.sample_pieces(coeffs, T, s, 1)
    acc = poly.sample_pieces(coeffs, T, s, 2)
    u = np.arange(n_pieces)[:, None] * lam + s[None, :] * lam  # point k at u = k + 1

    def cube_v(k):
        return (np.abs(pos - centers[k]) - half[k]).max(-1)

    k_hi = np.clip(np.ceil(u - 1e-9).astype(int) - 1, 0, M - 1)
    vc = cube_v(k_hi)
    between = (np.abs(u - np.round(u)) > 1e-9) & (k_hi >= 1) & (u - 1.0 >= -1e-9)
    vc = np.where(between, np.minimum(vc, cube_v(np.maximum(k_hi - 1, 0))), vc)
    head_in = (np.abs(np.asarray(head)[0] - centers[0]) - half[0]).max() <= 0.0
    if not head_in:
        vc = np.where(u - 1.0 < -1e-9, 0.0, vc)
    out = {"cube": float(max(vc.max(), 0.0))}
    for kind, v in limit_violations(vel, acc, limits,
                                    norm=lambda x: np.linalg.norm(x, axis=-1)).items():
        out[kind] = float(max(v.max(), 0.0))
    return out
