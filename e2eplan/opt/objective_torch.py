"""The corridor objective J(x, φ) in batched torch, twice differentiable by autograd.

Same formula as :mod:`e2eplan.opt.objective` (the numpy reference; see its docstring), for B
problems at once, float32 or float64, on the inputs' device. Differentiable in the decision
variables x = (q, τ) and in the parameters φ = (centers, half, head, tail); every piece is C²
(smoothed L1, smooth norms, GCOPTER's time map), so Hessians by ``torch.func`` exist. This is
the function the differentiable layer (DESIGN §8) differentiates implicitly.
"""

from __future__ import annotations

import torch

from e2eplan.opt import penalties
from e2eplan.opt.config import DEFAULT_RHO, Limits, SolverOptions
from e2eplan.opt.errors import PlanInputError
from e2eplan.traj import minco_torch


_OPS = None


def ops() -> "penalties.Ops":
    """The torch :class:`~e2eplan.opt.penalties.Ops` (built once)."""
    global _OPS
    if _OPS is None:
        _OPS = penalties.torch_ops()
    return _OPS


def smoothed_l1(x: torch.Tensor, mu: float) -> torch.Tensor:
    """GCOPTER's smoothed L1 (:func:`e2eplan.opt.penalties.smoothed_l1`), value only."""
    return penalties.smoothed_l1(x, mu, ops())[0]


def durations(tau: torch.Tensor, options: SolverOptions) -> torch.Tensor:
    """τ (B, N) → T (B, N) = duration_floor + T(τ)."""
    return options.duration_floor + minco_torch.tau_to_T(tau)


def _fractions(count: int, like: torch.Tensor) -> torch.Tensor:
    return torch.arange(1, count + 1, dtype=like.dtype, device=like.device) / count


def expand_half(half: torch.Tensor) -> torch.Tensor:
    """(B, M) cube half sides or (B, M, 3) box half extents → (B, M, 3)."""
    return half.unsqueeze(-1).expand(*half.shape, 3) if half.dim() == 2 else half


def constraint_points(coeffs: torch.Tensor, T: torch.Tensor, lam: int) -> torch.Tensor:
    """coeffs (B, N, 6, 3), T (B, N) → the Nλ constraint points (B, Nλ, 3), t = (j/λ)·T_i."""
    B, N = T.shape
    return minco_torch.sample_pieces(coeffs, T, _fractions(lam, T), 0).reshape(B, N * lam, 3)


def cost_terms(q: torch.Tensor, tau: torch.Tensor, head: torch.Tensor, tail: torch.Tensor,
               centers: torch.Tensor, half: torch.Tensor, limits: Limits | None = None,
               rho: float = DEFAULT_RHO, options: SolverOptions | None = None,
               pieces: int | None = None) -> dict[str, torch.Tensor]:
    """The terms of J, each (B,): ``energy``, ``time`` (ρΣT), ``cube``, ``between``,
    ``limits``, ``tie``."""
    limits = Limits() if limits is None else limits
    options = SolverOptions() if options is None else options
    n_pieces = tau.shape[-1]
    if pieces is not None and pieces != n_pieces:
        raise PlanInputError(f"pieces={pieces} but tau has {n_pieces} columns")
    M = centers.shape[1]
    if M % n_pieces or q.shape[1] != n_pieces - 1:
        raise PlanInputError(f"{M} cubes and q {tuple(q.shape)} do not fit {n_pieces} pieces")
    lam = M // n_pieces
    T = durations(tau, options)
    coeffs = minco_torch.coefficients(head, tail, q, T)
    s = _fractions(options.limit_samples, T)
    sampled = [minco_torch.sample_pieces(coeffs, T, s, d) for d in range(3)]
    pen = penalties.corridor_penalties(*sampled, head[:, 0], centers, expand_half(half), limits,
                                       options, lam, ops())
    tie_err = q - centers[:, lam - 1:M - 1:lam]
    return {"energy": minco_torch.energy(coeffs, T), "time": rho * T.sum(-1), **pen,
            "tie": options.weight_tie * (tie_err * tie_err).sum((-1, -2))}


def total_cost(q: torch.Tensor, tau: torch.Tensor, head: torch.Tensor, tail: torch.Tensor,
               centers: torch.Tensor, half: torch.Tensor, limits: Limits | None = None,
               rho: float = DEFAULT_RHO, options: SolverOptions | None = None,
               pieces: int | None = None) -> torch.Tensor:
    """J (B,) for q (B, N−1, 3), τ (B, N), head, tail (B, 3, 3), centers (B, Nλ, 3),
    half (B, Nλ) or (B, Nλ, 3). ``pieces`` (optional) must equal N."""
    return sum(cost_terms(q, tau, head, tail, centers, half, limits, rho, options,
                          pieces).values())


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


def dense_violation(coeffs: torch.Tensor, T: torch.Tensor, head: torch.Tensor,
                    centers: torch.Tensor, half: torch.Tensor, limits: Limits | None = None,
                    samples: int = 32) -> torch.Tensor:
    """The dense check in torch, on the inputs' device: coeffs (B, N, 6, 3), T (B, N), head
    (B, 3, 3), centers (B, Nλ, 3), half (B, Nλ) or (B, Nλ, 3) → the largest violation (B,)
    ≥ 0 of the cubes and the true limits (:func:`e2eplan.opt.dense.dense_terms`; inf where
    not finite). No gradient."""
    from e2eplan.opt.dense import dense_terms

    limits = Limits() if limits is None else limits
    with torch.no_grad():
        s = torch.arange(samples + 1, dtype=T.dtype, device=T.device) / samples
        pos, vel, acc = (minco_torch.sample_pieces(coeffs, T, s, d) for d in range(3))
        lam = centers.shape[1] // T.shape[1]
        terms = dense_terms(pos, vel, acc, head[:, 0], centers, expand_half(half), limits, lam,
                            ops())
        worst = torch.stack(list(terms.values()), 0).amax(0)
        finite = torch.isfinite(coeffs).flatten(1).all(1) & torch.isfinite(T).all(1)
        return torch.where(finite & torch.isfinite(worst), worst, torch.full_like(worst, float("inf")))
