"""The differentiable corridor optimizer as a ``torch.nn.Module`` (DESIGN §8, §12).

``CubeTrajectoryLayer.forward(head, tail, centers, half) -> (q, T, info)``:

1. **Solve** every problem with the fast batched solver, gradients off (numba L-BFGS on the
   CPU, the batched torch Newton solver on a GPU), warm-started from the cube centres, to a
   moderate tolerance.
2. **Polish** with damped Newton steps in float64 to a small gradient, so that the
   stationarity the implicit derivative relies on holds: on the CPU the compiled Newton of
   :mod:`e2eplan.opt.newton` (Hessian by central differences of the analytic gradient, all
   problems in parallel); on a GPU the torch Newton loop
   (:func:`e2eplan.opt.newton_torch.newton`, autograd Hessian), so the tensors stay on the
   device (the solve too: :func:`e2eplan.opt.solver_torch.solve_torch`, no numpy round trip).
3. **Backward** (``backward="implicit"``, default): return x* − stopgrad(H + εI)⁻¹∇ₓJ(x*, φ),
   whose value is x* and whose gradient is −(H + εI)⁻¹∇²ₓφJ (:mod:`e2eplan.opt.implicit`),
   φ = (centers, half, head, tail). Never by unrolling. Samples that did not converge get a zero
   gradient and ``info.converged = False``. ``backward="unroll"`` instead differentiates
   through ``unroll_iterations`` damped Newton iterations from the warm start (for comparison).
   On the CPU the torch objective is not evaluated at all: J, the energy and the dense check at
   x* come from one compiled call (:func:`e2eplan.opt.kernels.finish_batch`) and the backward is
   compiled too (:class:`~e2eplan.opt.compiled_autograd.NumbaImplicit`: v = (H + εI)⁻¹ ∂L/∂x*, then the exact mixed
   derivative ∂/∂φ [vᵀ∇ₓJ] by :func:`e2eplan.opt.kernels.param_grad_jvp`), the same numbers as
   the autograd graph of :func:`~e2eplan.opt.implicit.implicit_output` up to round-off, at a
   fraction of its time (benchmarks/bench_joint.py). :func:`trajectory_energy` likewise.

Well-posedness (DESIGN §8): the waypoints are weakly tied to their cube centres
(``tie_weight``), durations have a floor (``options.duration_floor``) and the Hessian is damped
(``damping``·max|diag H|·I). The tie matters more than its name says: where no penalty is
active, J = energy + ρΣT does not depend on how the total time is split between the pieces
(any split of one minimum-jerk curve, with the waypoints on it, costs the same), so without a
tie the time allocation is a flat valley (Hessian eigenvalues ~1e-5 against ~1e6) that
neither L-BFGS nor Newton crosses in a useful number of steps. With ``tie_weight`` = 1 (J per
m², against energies of 5–25 and ρΣT of 40–60) the share of network-like corridors that reach
stationarity went from 30–56 % to 72–75 % at the same cost (benchmarks/bench_planner.py).
The rest mostly have a piece shrinking to the duration floor, where no interior minimiser
exists; they are masked.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from enum import Enum

import numpy as np
import torch
from torch import nn

from e2eplan.opt.compiled_autograd import (NumbaEnergy, NumbaSolution, float64_array,
                                           numba_implicit_output)
from e2eplan.opt.config import DEFAULT_RHO, Limits, SolverOptions
from e2eplan.opt.errors import PlanInputError
from e2eplan.opt.implicit import implicit_output
from e2eplan.opt.newton_torch import newton
from e2eplan.opt.objective_torch import cost_terms, cost_x, dense_violation, durations, split_x
from e2eplan.opt.problem import pack_x, validate_options
from e2eplan.traj import minco_torch


class Backward(str, Enum):
    """How gradients flow through the optimum."""

    IMPLICIT = "implicit"
    """Implicit function theorem at the polished optimum (default)."""
    UNROLL = "unroll"
    """Autograd through the solver iterations (memory grows with iterations; for comparison)."""
    KKT = "kkt"
    """Hard-constraint variant: the KKT system of the active cube faces (:mod:`e2eplan.opt.kkt`)."""


@dataclass
class LayerInfo:
    """Per-sample diagnostics of one forward pass (tensors on the inputs' device)."""

    converged: torch.Tensor
    """(B,) bool: the polished solution is stationary (‖∇J‖∞ ≤ polish_tol·max(1, |J|)), finite."""
    iterations: torch.Tensor
    """(B,) int64: solver iterations (before the polish)."""
    cost: torch.Tensor
    """(B,) J at the returned solution."""
    energy: torch.Tensor
    """(B,) ∫‖jerk‖² dt of the returned trajectory."""
    max_violation: torch.Tensor
    """(B,) largest cube/limit violation of the returned trajectory, by the dense check
    (m, m/s, m/s²; :func:`e2eplan.opt.objective_torch.dense_violation`)."""
    grad_norm: torch.Tensor
    """(B,) ‖∇ₓJ‖∞ after the polish."""
    status: torch.Tensor
    """(B,) int64 solver status (see e2eplan.opt.constants.STATUS_NAMES)."""


def default_layer_options() -> SolverOptions:
    """Solver options of the layer: softer, wider penalties and an early L-BFGS stop.

    The expert's defaults (weights 1e4–2e4, smoothing 1 cm) make a stiff objective whose
    curvature changes over a centimetre; L-BFGS then stops at ‖∇J‖∞ ~ 1e-2…1 and Newton
    polishing cannot reach the stationarity implicit differentiation needs (measured on bent
    corridors: polished ‖∇J‖∞ up to 1e-2). With weights 1e3–2e3 and 5 cm smoothing, L-BFGS
    then a few Newton steps reach ‖∇J‖∞ ≤ 1e-9 on the same problems, at the price
    of cube violations up to ~5 mm (reported per sample in ``max_violation``).

    The L-BFGS stops early (‖∇J‖∞ ≤ 1e-5·max(1, |J|) or 300 iterations): past that point it
    crawls along the time-allocation valley (see the module docstring), while the compiled
    Newton polish finishes in a few steps of ~0.2 ms.
    """
    return dataclasses.replace(
        SolverOptions(),
        weight_cube=2.0e3, weight_between=2.0e3, smoothing_cube=5.0e-2,
        weight_speed=1.0e3, weight_acc=1.0e3, weight_thrust=1.0e3, weight_tilt=1.0e3, smoothing_dyn=5.0e-2,
        grad_tol=1.0e-5, rel_cost_tol=1.0e-15, max_iterations=300,
    )


class CubeTrajectoryLayer(nn.Module):
    """MINCO trajectory inside Nλ cubes, differentiable in the cubes and boundary states.

    pieces N, lam λ: Nλ cubes per sample. limits, rho, options: the objective (as
    :func:`e2eplan.opt.plan_in_cubes`); ``tie_weight`` overrides ``options.weight_tie`` (the weak
    tie of waypoints to cube centres, which keeps the Hessian well posed). ``solver``: "numba",
    "torch" or "auto" (numba on CPU inputs, torch on GPU inputs); it picks both the solve and
    the polish, and "torch" never leaves the inputs' device (no numpy). The polish runs up to
    ``polish_steps`` Newton steps, stopping once ‖∇J‖∞ ≤ ``polish_target``; a sample counts as
    converged when ‖∇J‖∞ ≤ ``polish_tol``·max(1, |J|) afterwards. On the CPU, the samples that
    are not converged then get a second round: L-BFGS from the polished point to 1e-7 with
    ``retry_iterations`` (0: none), then the polish again (stiff corridors need it; on network
    corridors it lifts the stationary share from ~70 % to ~95 % for about twice the time).
    """

    def __init__(
        self,
        pieces: int = 4,
        lam: int = 5,
        limits: Limits | None = None,
        rho: float = DEFAULT_RHO,
        options: SolverOptions | None = None,
        backward: str | Backward = Backward.IMPLICIT,
        *,
        solver: str = "auto",
        tie_weight: float | None = 1.0,
        damping: float = 1e-9,
        polish_steps: int = 20,
        polish_tol: float = 1e-6,
        polish_target: float = 1e-10,
        unroll_iterations: int = 80,
        retry_iterations: int = 2000,
    ) -> None:
        super().__init__()
        try:
            self.backward_mode = Backward(backward)
        except ValueError:
            raise PlanInputError(f"backward must be 'implicit', 'unroll' or 'kkt', got {backward!r}") from None
        if solver not in ("auto", "numba", "torch"):
            raise PlanInputError(f"solver must be 'auto', 'numba' or 'torch', got {solver!r}")
        options = default_layer_options() if options is None else options
        if tie_weight is not None:
            options = dataclasses.replace(options, weight_tie=float(tie_weight))
        self.pieces, self.lam = int(pieces), int(lam)
        self.limits = Limits() if limits is None else limits
        self.rho = float(rho)
        if self.pieces < 1 or self.lam < 1:
            raise PlanInputError(f"pieces and lam must be >= 1, got {pieces}, {lam}")
        validate_options(self.limits, options, self.rho, self.lam)
        self.options = options
        self.solver = solver
        self.damping = float(damping)
        self.polish_steps = int(polish_steps)
        self.polish_tol = float(polish_tol)
        self.polish_target = float(polish_target)
        self.unroll_iterations = int(unroll_iterations)
        self.retry_iterations = int(retry_iterations)

    # ------------------------------------------------------------------ helpers

    def extra_repr(self) -> str:
        return f"pieces={self.pieces}, lam={self.lam}, rho={self.rho}, backward={self.backward_mode.value}"

    def _f(self, x, head, tail, centers, half):
        """J (B,) at x (B, 4N−3): the batch objective of the Newton loop and the implicit step."""
        return cost_x(x, head, tail, centers, half, self.limits, self.rho, self.options)

    def _check(self, head, tail, centers, half) -> None:
        M = self.pieces * self.lam
        B = centers.shape[0] if centers.dim() == 3 else -1
        if centers.shape != (B, M, 3):
            raise PlanInputError(f"centers must be (B, {M}, 3), got {tuple(centers.shape)}")
        if half.shape not in ((B, M), (B, M, 3)):
            raise PlanInputError(f"half must be (B, {M}) or (B, {M}, 3), got {tuple(half.shape)}")
        if head.shape != (B, 3, 3) or (tail is not None and tail.shape != (B, 3, 3)):
            raise PlanInputError(f"head and tail must be ({B}, 3, 3) rows p, v, a, got "
                                 f"{tuple(head.shape)} and {None if tail is None else tuple(tail.shape)}")
        h = half.detach()
        bad = torch.isfinite(h) & (h <= self.options.cube_margin)
        if bool(bad.any()):
            need = "> 0" if self.options.cube_margin == 0 else f"> cube_margin = {self.options.cube_margin}"
            raise PlanInputError(f"half: cube half sides must be {need}, found {float(h[bad].min()):g} "
                                 f"({int(bad.sum())} entries)")

    def _to_x(self, q: np.ndarray, T: np.ndarray, device) -> torch.Tensor:
        """(q (B, N−1, 3), T (B, N)) numpy → x (B, 4N−3) float64 = [q, τ(T − floor)], finite."""
        x = torch.as_tensor(pack_x(q, T, self.options), dtype=torch.float64, device=device)
        return torch.where(torch.isfinite(x), x, torch.zeros_like(x))

    def _use_torch(self, centers: torch.Tensor) -> bool:
        return self.solver == "torch" or (self.solver == "auto" and centers.device.type != "cpu")

    def _solve(self, head, tail, centers, half) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Fast solve, no gradients → (x (B, 4N−3) float64, iterations, status), on the inputs'
        device. The torch solver works on the tensors themselves (no numpy round trip)."""
        if self._use_torch(centers):
            from e2eplan.opt.solver_torch import solve_torch

            with torch.no_grad():
                sol = solve_torch(head.detach(), tail.detach(), centers.detach(), half.detach(),
                                  self.limits, self.rho, self.options, self.pieces)
            return sol.x, sol.iterations, sol.status
        from e2eplan.opt.planner import plan_in_cubes_batch

        res = plan_in_cubes_batch(*(float64_array(a) for a in (head, tail, centers, half)), self.limits,
                                  rho=self.rho, options=self.options, pieces=self.pieces)
        dev = centers.device
        as_t = lambda a, dt: torch.as_tensor(np.asarray(a), dtype=dt, device=dev)  # noqa: E731
        return self._to_x(res.q, res.T, dev), as_t(res.iterations, torch.int64), as_t(res.status, torch.int64)

    def _polish_numba(self, head, tail, centers, half, x):
        """The compiled Newton polish (CPU), with the retry round of the class docstring
        → (x (B, n), ‖∇J‖∞ (B,), H (B, n, n)), float64 tensors."""
        from e2eplan.opt.planner import plan_in_cubes_batch, polish_batch
        from e2eplan.opt.problem import unpack_x

        arrays = [float64_array(a) for a in (head, tail, centers, half)]
        polish = lambda x0, rows: polish_batch(  # noqa: E731
            x0, *(a[rows] for a in arrays), self.limits, rho=self.rho, options=self.options,
            pieces=self.pieces, steps=self.polish_steps, grad_tol=self.polish_target, damping=self.damping)
        x_np = float64_array(x)
        rows = np.arange(x_np.shape[0])
        xs, H, cost, _, gnorm, _, _ = polish(x_np, rows)
        stationary = np.isfinite(gnorm) & (gnorm <= self.polish_tol * np.maximum(1.0, np.abs(cost)))  # forward()'s rule
        retry = rows[~stationary]
        if self.retry_iterations > 0 and retry.size:
            slow = dataclasses.replace(self.options, grad_tol=1e-7, max_iterations=self.retry_iterations)
            start = np.where(np.isfinite(xs[retry]), xs[retry], x_np[retry])
            res = plan_in_cubes_batch(*(a[retry] for a in arrays), self.limits, rho=self.rho, options=slow,
                                      pieces=self.pieces, init=unpack_x(start, self.pieces, self.options))
            x2, H2, _, _, g2, _, _ = polish(pack_x(res.q, res.T, self.options), retry)
            better = np.isfinite(g2) & ~(g2 >= gnorm[retry])
            xs[retry[better]], H[retry[better]], gnorm[retry[better]] = x2[better], H2[better], g2[better]
        as_t = lambda a: torch.as_tensor(a, dtype=torch.float64)  # noqa: E731
        gnorm = np.where(np.isfinite(gnorm), gnorm, np.inf)
        return as_t(np.where(np.isfinite(xs), xs, x_np)), as_t(gnorm), as_t(np.where(np.isfinite(H), H, 0.0))

    def _finish_numba(self, head, tail, centers, half, x, H):
        """J, energy and the dense check at the polished x (B, n) and the Hessian's factor, in
        one compiled call → (cost, energy, max_violation (B,) float64 tensors, NumbaSolution)."""
        from e2eplan.opt import kernels
        from e2eplan.opt.problem import pack_params, prepare_batch

        h, t, c, s, lam = prepare_batch(*(float64_array(a) for a in (head, tail, centers, half)), self.pieces,
                                        self.options)
        prm = pack_params(self.limits, self.options, self.rho, lam)
        x_np, H_np = float64_array(x), float64_array(H)
        B, n = x_np.shape
        L = np.zeros((B, n, n))
        cost, energy, viol = np.empty(B), np.empty(B), np.empty(B)
        step_ok = np.zeros(B, dtype=np.bool_)
        kernels.finish_batch(x_np, self.pieces, h, t, c, s, prm, self.damping, H_np, L, cost, energy,
                             np.empty((B, n)), viol, step_ok)
        as_t = lambda a: torch.as_tensor(a, dtype=torch.float64, device=centers.device)  # noqa: E731
        return as_t(cost), as_t(energy), as_t(viol), NumbaSolution(x_np, L, step_ok, (h, t, c, s, prm, self.pieces))

    def _warm_start(self, head, tail, centers) -> torch.Tensor:
        """The solver's warm start (cube centres, durations from distance / speed) as x (B, 4N−3)."""
        from e2eplan.opt.solver_torch import warm_start_x

        return warm_start_x(head.detach(), tail.detach(), centers.detach(), self.pieces, self.options)

    def _unroll(self, params: tuple[torch.Tensor, ...], x0: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The Newton loop from x0 with the whole graph kept (``keep_graph``); → (x, ‖∇J‖∞ at
        the last iterate). x is differentiable in the parameters through every iteration."""
        r = newton(self._f, x0, params, steps=self.unroll_iterations, grad_tol=0.0,
                   damping=self.damping, keep_graph=True)
        return r.x, r.grad_norm

    # ------------------------------------------------------------------ forward

    def forward(
        self, head: torch.Tensor, tail: torch.Tensor | None, centers: torch.Tensor, half: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, LayerInfo]:
        """head (B,3,3), tail (B,3,3) or None (last cube centre at rest), centers (B,Nλ,3),
        half (B,Nλ) (or (B,Nλ,3)) → q (B,N−1,3), T (B,N), info. Outputs have the centres' dtype."""
        out_dtype = centers.dtype
        if tail is None:
            zeros = torch.zeros_like(centers[:, -1])
            tail = torch.stack([centers[:, -1], zeros, zeros], dim=1)
        self._check(head, tail, centers, half)
        h64, t64, c64, s64 = (a.to(torch.float64) for a in (head, tail, centers, half))
        finite_in = torch.stack(
            [torch.isfinite(a.detach()).flatten(1).all(1) for a in (h64, t64, c64, s64)], 0
        ).all(0)
        clean = lambda a: torch.where(torch.isfinite(a), a, torch.zeros_like(a))  # noqa: E731
        h64, t64, c64, s64 = (clean(a) for a in (h64, t64, c64, s64))
        x_solver, iterations, status = self._solve(h64, t64, c64, s64)
        params = (h64, t64, c64, s64)
        needs_grad = torch.is_grad_enabled() and any(a.requires_grad for a in (head, tail, centers, half))

        unroll = self.backward_mode is Backward.UNROLL and needs_grad
        compiled = not unroll and not self._use_torch(c64)  # the CPU path, numba throughout
        if unroll:
            x_out, gnorm = self._unroll((h64, t64, c64, s64), self._warm_start(h64, t64, c64))
            x_value = x_out.detach()
        elif compiled:
            x_value, gnorm, H = self._polish_numba(h64, t64, c64, s64, x_solver)
        else:  # the torch Newton loop, on the device
            r = newton(self._f, x_solver, params, steps=self.polish_steps, damping=self.damping,
                       grad_tol=self.polish_target, keep_best=True)
            x_value, gnorm, H = r.x, r.grad_norm, r.hessian
        if compiled:  # J, the energy and the dense check by the kernels (equal to the torch ones)
            cost, energy, viol, sol = self._finish_numba(h64, t64, c64, s64, x_value, H)
        else:
            with torch.no_grad():  # J and the dense check at the returned solution, once
                q_v, tau_v = split_x(x_value, self.pieces)
                terms = cost_terms(q_v, tau_v, h64, t64, c64, s64, self.limits, self.rho, self.options)
                cost = sum(terms.values())
                energy = terms["energy"]
                T_v = durations(tau_v, self.options)
                viol = dense_violation(minco_torch.coefficients(h64, t64, q_v, T_v), T_v, h64, c64,
                                       s64, self.limits, self.options.check_samples)
        converged = finite_in & torch.isfinite(cost) & (gnorm <= self.polish_tol * cost.abs().clamp_min(1.0))
        if not needs_grad:
            x_out = x_value
        elif self.backward_mode is Backward.KKT:
            from e2eplan.opt.kkt import kkt_output

            x_out, _, _ = kkt_output(
                x_value, h64, t64, c64, s64, self.limits, self.rho, self.options, self.lam,
                mask=converged, damping=self.damping,
            )
        elif compiled:
            x_out = numba_implicit_output(x_value, params, sol, converged)
        elif not unroll:
            x_out = implicit_output(self._f, x_value, params, H, damping=self.damping, mask=converged)
        q, tau = split_x(x_out, self.pieces)
        T = durations(tau, self.options)
        info = LayerInfo(
            converged=converged,
            iterations=iterations,
            cost=torch.where(torch.isfinite(cost), cost, torch.full_like(cost, float("inf"))).to(out_dtype),
            energy=energy.to(out_dtype),
            max_violation=viol.to(out_dtype),
            grad_norm=gnorm.to(out_dtype),
            status=status,
        )
        return q.to(out_dtype), T.to(out_dtype), info


def trajectory_coefficients(head: torch.Tensor, tail: torch.Tensor, q: torch.Tensor, T: torch.Tensor) -> torch.Tensor:
    """Coefficients (B, N, 6, 3) of the layer's output (differentiable), for losses on the trajectory."""
    return minco_torch.coefficients(head, tail, q, T)


def trajectory_energy(head: torch.Tensor, tail: torch.Tensor, q: torch.Tensor, T: torch.Tensor) -> torch.Tensor:
    """∫‖jerk‖² dt (B,) of the layer's output (differentiable in all four; head, tail (B, 3, 3),
    q (B, N−1, 3), T (B, N)). On CPU tensors of one floating dtype, the compiled value and
    gradient (:class:`~e2eplan.opt.compiled_autograd.NumbaEnergy`, once differentiable); elsewhere (a GPU, mixed dtypes)
    the torch MINCO solve."""
    args = (head, tail, q, T)
    dtypes = {a.dtype for a in args}
    if all(a.device.type == "cpu" for a in args) and len(dtypes) == 1 and next(iter(dtypes)).is_floating_point \
            and T.dim() == 2 and T.shape[1] >= 1 and q.shape == (T.shape[0], T.shape[1] - 1, 3):
        return NumbaEnergy.apply(*args)
    return minco_torch.energy(minco_torch.coefficients(head, tail, q, T), T)
