"""Hard-constraint implicit gradients: the paper's KKT derivative with the active cube faces.

The penalty layer differentiates the stationarity of the penalised objective. The paper instead
differentiates the KKT conditions of the constrained problem

    min_x F(x, φ)   s.t.   a_i(x, φ) = s_i (p_{j_i,k_i}(x) − c_{j_i,k_i}) − h_{j_i} ≤ 0,

where F is J without the constraint points' cube penalties (energy, ρΣT, the between-points
and dynamic-limit penalties, waypoint tie)
and a runs over the 2·3·Nλ cube faces. At the penalty solution x* the faces with a violation
(a_i > 0, where the penalty acts) are taken as the active set and treated as equalities;
their multipliers η are the least-squares solution of ∇ₓF + Aᵀη = 0 (clipped at 0). Every
sample's system is padded to all 2·3·Nλ faces: an inactive face i gets the row η_i = 0, so

    K = [[∇²ₓₓL, Aᵀ M], [M A, I − M]],   r(x, η, φ) = [∇ₓF + Aᵀ M η, M a + (I − M) η]

with M the diagonal active mask, and (dx, dη)/dφ = −K⁻¹ ∂r/∂φ. As in :mod:`e2eplan.opt.implicit`,
the returned x has the value x* and this derivative: x* − (s − stopgrad(s)), s = stopgrad(K)⁻¹ r.

The two derivatives agree when the penalties are stiff and the active set does not change
under the perturbation. They differ (measured in tests/opt/test_kkt.py) where the penalty is
soft: a penalised point is pushed back only in proportion to the penalty's curvature, so it
"gives" when a cube face moves, while a hard face carries the point with it exactly.
"""

from __future__ import annotations

import torch

from e2eplan.opt.config import Limits, SolverOptions
from e2eplan.opt import objective_torch
from e2eplan.opt.newton_torch import gradient, hessian
from e2eplan.opt.objective_torch import cost_terms, durations, expand_half, split_x
from e2eplan.traj import minco_torch


def constraint_points(x: torch.Tensor, head: torch.Tensor, tail: torch.Tensor, lam: int, options: SolverOptions) -> torch.Tensor:
    """The Nλ constraint points (B, Nλ, 3) of the trajectory with decision vector x (B, 4N−3)."""
    pieces = (x.shape[1] + 3) // 4
    q, tau = split_x(x, pieces)
    T = durations(tau, options)
    return objective_torch.constraint_points(minco_torch.coefficients(head, tail, q, T), T, lam)


def face_values(x, head, tail, centers, half, lam: int, options: SolverOptions) -> torch.Tensor:
    """a (B, 2·3·Nλ): [+ side of every point and axis, then − side]; a ≤ 0 inside the cube."""
    p = constraint_points(x, head, tail, lam, options)
    h3 = expand_half(half)
    off = p - centers
    return torch.cat([(off - h3).flatten(1), (-off - h3).flatten(1)], dim=1)


def _smooth_part(x, head, tail, centers, half, limits, rho, options):
    pieces = (x.shape[1] + 3) // 4
    q, tau = split_x(x, pieces)
    t = cost_terms(q, tau, head, tail, centers, half, limits, rho, options)
    return sum(v for k, v in t.items() if k != "cube")


def kkt_output(
    x_star: torch.Tensor,
    head: torch.Tensor,
    tail: torch.Tensor,
    centers: torch.Tensor,
    half: torch.Tensor,
    limits: Limits,
    rho: float,
    options: SolverOptions,
    lam: int,
    *,
    mask: torch.Tensor | None = None,
    damping: float = 1e-9,
    active_tol: float = 0.0,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """x* (B, D) with the hard-constraint KKT derivative attached.

    Returns (x_out (B, D), multipliers (B, 2·3·Nλ) detached, active (B, 2·3·Nλ) bool). Samples
    where ``mask`` is False, or whose KKT matrix is singular, get a zero gradient.
    """
    x_star = x_star.detach()
    B, D = x_star.shape
    dh, dt, dc, ds = (a.detach() for a in (head, tail, centers, half))

    def F(x, h, t, c, s):
        return _smooth_part(x, h, t, c, s, limits, rho, options)

    def a_single(x, h, t, c, s):
        return face_values(x[None], h[None], t[None], c[None], s[None], lam, options)[0]

    with torch.no_grad():
        a_val = face_values(x_star, dh, dt, dc, ds, lam, options)
    active = a_val > active_tol
    M = active.to(x_star.dtype)
    A = torch.func.vmap(torch.func.jacrev(a_single))(x_star, dh, dt, dc, ds)  # (B, F, D)
    _, gF = gradient(F, x_star, (dh, dt, dc, ds))  # (B, D)
    Am = A * M[..., None]
    nF = A.shape[1]
    eyeF = torch.eye(nF, dtype=x_star.dtype, device=x_star.device)
    G = Am @ Am.transpose(-1, -2) + torch.diag_embed(1.0 - M) + 1e-12 * eyeF
    multipliers = -torch.linalg.solve(G, (Am @ gF[..., None])[..., 0]) * M
    multipliers = multipliers.clamp_min(0.0)

    def lagrangian(x, h, t, c, s, mult):
        return F(x, h, t, c, s) + (mult * face_values(x, h, t, c, s, lam, options)).sum(-1)

    H_L = hessian(lagrangian, x_star, (dh, dt, dc, ds, multipliers))
    scale = H_L.diagonal(dim1=-2, dim2=-1).abs().amax(-1).clamp_min(1.0)
    eyeD = torch.eye(D, dtype=x_star.dtype, device=x_star.device)
    top = torch.cat([H_L + (damping * scale)[:, None, None] * eyeD, Am.transpose(-1, -2)], dim=2)
    bottom = torch.cat([Am, torch.diag_embed(1.0 - M) - damping * torch.diag_embed(M)], dim=2)
    K = torch.cat([top, bottom], dim=1)  # (B, D + F, D + F)

    # residual, differentiable in φ = (head, tail, centers, half)
    _, gF_live = gradient(F, x_star, (head, tail, centers, half))
    a_live = face_values(x_star, head, tail, centers, half, lam, options)
    r = torch.cat([gF_live + (Am.transpose(-1, -2) @ multipliers[..., None])[..., 0], M * a_live + (1.0 - M) * multipliers], dim=1)
    sol, info = torch.linalg.solve_ex(K, r[..., None])
    ok = (info == 0) & torch.isfinite(sol).flatten(1).all(1)
    if mask is not None:
        ok = ok & mask
    step = torch.where(ok[:, None], sol[:, :D, 0], torch.zeros_like(sol[:, :D, 0]))
    return x_star - (step - step.detach()), multipliers.detach(), active
