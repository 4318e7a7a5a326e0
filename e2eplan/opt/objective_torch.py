"""The corridor objective J(x, φ) in batched torch, twice differentiable by autograd.

Same formula as :mod:`e2eplan.opt.objective` (the numpy reference; see its docstring), for B
problems at once, float32 or float64, on the inputs' device. Differentiable in the decision
variables x = (q, τ) and in the parameters φ = (centers, half, head, tail); every piece is C²
(smoothed L1, smooth norms, GCOPTER's time map), so Hessians by ``torch.func`` exist. This is
the function the differentiable layer (DESIGN §8) differentiates implicitly.
"""

from __future__ import annotations

import math

import torch

from e2eplan.opt.config import DEFAULT_RHO, Limits, SolverOptions
from e2eplan.opt.constants import NORM_EPS
from e2eplan.opt.errors import PlanInputError
from e2eplan.traj import minco_torch
from e2eplan.traj.flatness import GRAVITY


def smoothed_l1(x: torch.Tensor, mu: float) -> torch.Tensor:
    """GCOPTER's smoothed L1 (C²): 0 (x ≤ 0), (μ − x/2)(x/μ)³ (0 < x < μ), x − μ/2 (x ≥ μ)."""
    xc = x.clamp(0.0, mu)
    r = xc / mu
    inner = (mu - 0.5 * xc) * r * r * r
    return torch.where(x >= mu, x - 0.5 * mu, inner)


def smooth_norm(v: torch.Tensor) -> torch.Tensor:
    """(..., 3) → (...,) √(v·v + ε)."""
    return torch.sqrt((v * v).sum(-1) + NORM_EPS)


def durations(tau: torch.Tensor, options: SolverOptions) -> torch.Tensor:
    """τ (B, N) → T (B, N) = duration_floor + T(τ)."""
    return options.duration_floor + minco_torch.tau_to_T(tau)


def _fractions(count: int, like: torch.Tensor) -> torch.Tensor:
    return torch.arange(1, count + 1, dtype=like.dtype, device=like.device) / count


def expand_half(half: torch.Tensor) -> torch.Tensor:
    """(B, M) cube half sides or (B, M, 3) box half extents → (B, M, 3)."""
    return half.unsqueeze(-1).expand(*half.shape, 3) if half.dim() == 2 else half


def cost_terms(q: torch.Tensor, tau: torch.Tensor, head: torch.Tensor, tail: torch.Tensor,
               centers: torch.Tensor, half: torch.Tensor, limits: Limits | None = None,
               rho: float = DEFAULT_RHO, options: SolverOptions | None = None,
               pieces: int | None = None) -> dict[str, torch.Tensor]:
    """The terms of J, each (B,): ``energy``, ``time`` (ρΣT), ``cube``, ``limits``, ``tie``."""
    limits = Limits() if limits is None else limits
    options = SolverOptions() if options is None else options
    n_pieces = tau.shape[-1]
    if pieces is not None and pieces != n_pieces:
        raise PlanInputError(f"pieces={pieces} but tau has {n_pieces} columns")
    M = centers.shape[1]
    if M % n_pieces or q.shape[1] != n_pieces - 1:
        raise PlanInputError(f"{M} cubes and q {tuple(q.shape)} do not fit {n_pieces} pieces")
    lam = M // n_pieces
    half3 = expand_half(half) - options.cube_margin
    T = durations(tau, options)
    coeffs = minco_torch.coefficients(head, tail, q, T)
    energy = minco_torch.energy(coeffs, T)
    time = rho * T.sum(-1)
    pos = minco_torch.sample_pieces(coeffs, T, _fractions(lam, T), 0).reshape(q.shape[0], M, 3)
    off = pos - centers
    mu_c = options.smoothing_cube
    cube = options.weight_cube * (smoothed_l1(off - half3, mu_c)
                                  + smoothed_l1(-off - half3, mu_c)).sum((-1, -2))
    s = _fractions(options.limit_samples, T)
    vel = minco_torch.sample_pieces(coeffs, T, s, 1)
    acc = minco_torch.sample_pieces(coeffs, T, s, 2)
    f = acc + torch.tensor([0.0, 0.0, GRAVITY], dtype=acc.dtype, device=acc.device)
    fn = smooth_norm(f)
    mu_d = options.smoothing_dyn
    cos_tilt = math.cos(math.radians(limits.tilt_max_deg))
    dyn = (options.weight_speed * smoothed_l1(smooth_norm(vel) - limits.v_max, mu_d)
           + options.weight_acc * smoothed_l1(smooth_norm(acc) - limits.a_max, mu_d)
           + options.weight_thrust * (smoothed_l1(fn - limits.thrust_max, mu_d)
                                      + smoothed_l1(limits.thrust_min - fn, mu_d))
           + options.weight_tilt * smoothed_l1(cos_tilt * fn - f[..., 2], mu_d))
    tie_err = q - centers[:, lam - 1:M - 1:lam]
    tie = options.weight_tie * (tie_err * tie_err).sum((-1, -2))
    return {"energy": energy, "time": time, "cube": cube, "limits": dyn.sum((-1, -2)),
            "tie": tie}


def total_cost(q: torch.Tensor, tau: torch.Tensor, head: torch.Tensor, tail: torch.Tensor,
               centers: torch.Tensor, half: torch.Tensor, limits: Limits | None = None,
               rho: float = DEFAULT_RHO, options: SolverOptions | None = None,
               pieces: int | None = None) -> torch.Tensor:
    """J (B,) for q (B, N−1, 3), τ (B, N), head, tail (B, 3, 3), centers (B, Nλ, 3),
    half (B, Nλ) or (B, Nλ, 3). ``pieces`` (optional) must equal N."""
    terms = cost_terms(q, tau, head, tail, centers, half, limits, rho, options, pieces)
    return terms["energy"] + terms["time"] + terms["cube"] + terms["limits"] + terms["tie"]


def split_x(x: torch.Tensor, pieces: int) -> tuple[torch.Tensor, torch.Tensor]:
    """x (B, 4N−3) = [q row-major, τ] → (q (B, N−1, 3), τ (B, N)) (the kernels' layout)."""
    nq = 3 * (pieces - 1)
    return x[:, :nq].reshape(x.shape[0], pieces - 1, 3), x[:, nq:]


def join_x(q: torch.Tensor, tau: torch.Tensor) -> torch.Tensor:
    """(q (B, N−1, 3), τ (B, N)) → x (B, 4N−3)."""
    return torch.cat([q.reshape(q.shape[0], -1), tau], dim=1)


def cost_x(x: torch.Tensor, head, tail, centers, half, limits: Limits | None = None,
           rho: float = DEFAULT_RHO, options: SolverOptions | None = None) -> torch.Tensor:
    """J (B,) of the flat decision vector x (B, 4N−3)."""
    pieces = (x.shape[1] + 3) // 4
    q, tau = split_x(x, pieces)
    return total_cost(q, tau, head, tail, centers, half, limits, rho, options)
