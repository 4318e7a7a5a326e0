"""``LearnedPlanner``: depth image + state + goal → a flyable trajectory (DESIGN §7, §12).

Order of one ``plan`` call, each step timed into ``latency_ms``:

1. *preprocess*: numpy inputs → float32 tensors (non-finite depth reads as no return);
2. *network*: encoder, primitive logits, the top-k primitives' corridors in one batch;
3. *optimisation*: the k corridors in one call of the fast batched solver
   (:func:`e2eplan.opt.plan_in_cubes_batch`, numba L-BFGS, no polish, no autograd); with
   ``optimize=False`` instead the top-1 cube centres at the piece ends are joined by the
   unconstrained minimum-jerk MINCO (durations from the solver's warm start) — a baseline like
   iPlanner's spline through network points;
4. *selection*: the lowest-cost candidate that converged and is feasible.

Boundary states (DESIGN §8): head (0, v, a) in the planning frame, tail (last cube centre, 0, 0).
Never NaN: when no candidate is usable the result has ``ok = False`` and a finite trajectory
(the lowest-cost finite candidate, else hovering at the origin).
"""

from __future__ import annotations

import dataclasses
import os
import time
from dataclasses import dataclass, field

import numpy as np
import torch

from e2eplan.model.network import PlannerNet
from e2eplan.opt.config import DEFAULT_RHO, Limits, SolverOptions


def inference_options() -> SolverOptions:
    """Solver options of inference and validation: the layer's objective (so the network plans at
    test time with the penalties it was trained through), with the solver's default stopping test
    (‖∇J‖∞ ≤ 1e-5·max(1, |J|), ≤ 300 iterations) instead of the layer's tight 1e-7 that only the
    implicit derivative needs."""
    from e2eplan.opt.layer import default_layer_options

    base = SolverOptions()
    return dataclasses.replace(default_layer_options(), grad_tol=base.grad_tol, rel_cost_tol=base.rel_cost_tol, max_iterations=base.max_iterations)


@dataclass
class PlanOutcome:
    """One plan, in the planning frame (float64 numpy)."""

    coeffs: np.ndarray
    """(N, 6, 3) MINCO coefficients, ascending powers of local time."""
    durations: np.ndarray
    """(N,) piece durations, s."""
    cube_center: np.ndarray
    """(Nλ, 3) the chosen corridor's cube centres."""
    cube_half: np.ndarray
    """(Nλ,) its half sides."""
    primitive: int
    """The chosen primitive (index into the library)."""
    cost: float
    """Objective J of the optimised trajectory (energy + ρΣT for optimize=False); inf when nothing finite came out."""
    energy: float
    """∫‖jerk‖² dt of the trajectory."""
    ok: bool
    """The trajectory converged and is feasible (finite, for optimize=False)."""
    latency_ms: dict[str, float] = field(default_factory=dict)
    """preprocess, network, optimisation, selection, total (ms)."""
    candidates: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    """(k,) the primitives tried, most likely first."""
    candidate_cost: np.ndarray = field(default_factory=lambda: np.zeros(0))
    """(k,) their costs (inf where not ok)."""


class LearnedPlanner:
    """The trained network plus the embedded optimiser; ``plan`` is the entry point (DESIGN §12)."""

    def __init__(self, net: PlannerNet, *, top_k: int = 3, optimize: bool = True, pieces: int = 4, lam: int = 5,
                 limits: Limits | None = None, rho: float = DEFAULT_RHO, options: SolverOptions | None = None) -> None:
        if top_k < 1:
            raise ValueError(f"top_k must be >= 1, got {top_k}")
        if pieces * lam != net.arch.n_points:
            raise ValueError(f"pieces*lam = {pieces * lam} does not match the network's Nλ = {net.arch.n_points}")
        self.net = net.eval()
        self.top_k, self.optimize = int(top_k), bool(optimize)
        self.pieces, self.lam = int(pieces), int(lam)
        self.limits = Limits() if limits is None else limits
        self.rho = float(rho)
        self.options = inference_options() if options is None else options

    @classmethod
    def from_files(cls, model_h5: str | os.PathLike, primitives_h5: str | os.PathLike, top_k: int = 3, optimize: bool = True) -> "LearnedPlanner":
        """Load a model file and check it against the primitive library (K, Nλ and the primitives themselves).

        The objective (pieces, λ, limits, ρ) is the one the model was trained with (its stored config).
        """
        from e2eplan.artifacts import require_attr_match
        from e2eplan.errors import ArtifactError
        from e2eplan.primitives.io import read_primitives
        from e2eplan.train.checkpoint import load_trained  # the model file is train's artifact

        net, _, common = load_trained(model_h5)
        lib = read_primitives(primitives_h5)
        require_attr_match(primitives_h5, "K against the model's", net.arch.k, lib.k)
        require_attr_match(primitives_h5, "Nλ against the model's", net.arch.n_points, lib.n_points)
        if not np.allclose(net.primitives.numpy(), lib.primitives, atol=1e-5):
            raise ArtifactError(f"{primitives_h5}: not the primitive library the model {model_h5} was trained with")
        return cls(net, top_k=top_k, optimize=optimize, pieces=common.pieces, lam=common.lam, limits=common.limits, rho=common.rho)

    # ------------------------------------------------------------------ plan

    def plan(self, depth: np.ndarray, velocity: np.ndarray, acceleration: np.ndarray, goal: np.ndarray) -> PlanOutcome:
        """depth (H, W) metres, velocity, acceleration, goal (3,) planning frame → :class:`PlanOutcome`."""
        t0 = time.perf_counter()
        H, W = self.net.arch.height, self.net.arch.width
        d = np.asarray(depth, dtype=np.float32)
        if d.shape != (H, W):
            raise ValueError(f"depth must be ({H}, {W}), got {d.shape}")
        state = [np.nan_to_num(np.asarray(x, dtype=np.float32).reshape(3), nan=0.0, posinf=0.0, neginf=0.0) for x in (velocity, acceleration, goal)]
        dt = torch.from_numpy(d)[None]
        v, a, g = (torch.from_numpy(x)[None] for x in state)
        t1 = time.perf_counter()
        with torch.inference_mode():
            prim, centers, half = self.net.top_k(dt, v, a, g, self.top_k if self.optimize else 1)
        prim, centers, half = prim[0].numpy().astype(np.int64), centers[0].double().numpy(), half[0].double().numpy()
        t2 = time.perf_counter()
        head = np.stack([np.zeros(3), state[0].astype(np.float64), state[1].astype(np.float64)])
        k = len(prim)
        if self.optimize:
            from e2eplan.opt import plan_in_cubes_batch

            res = plan_in_cubes_batch(np.repeat(head[None], k, 0), None, centers, half, self.limits, rho=self.rho, options=self.options, pieces=self.pieces)
            coeffs, T, cost, energy, ok = res.coeffs, res.T, res.cost, res.energy, res.ok
        else:
            coeffs, T, cost, energy, ok = self._spline(head, centers[0])
        t3 = time.perf_counter()
        finite = np.isfinite(cost) & np.isfinite(coeffs.reshape(k, -1)).all(1) & np.isfinite(T).all(1)
        usable = ok & finite
        cand_cost = np.where(usable, cost, np.inf)
        if usable.any():
            j = int(np.argmin(cand_cost))
        elif finite.any():
            j = int(np.argmin(np.where(finite, cost, np.inf)))
        else:
            j = -1
        if j >= 0:
            out = PlanOutcome(coeffs=coeffs[j].copy(), durations=T[j].copy(), cube_center=centers[j].copy(), cube_half=half[j].copy(),
                              primitive=int(prim[j]), cost=float(cost[j]), energy=float(energy[j]), ok=bool(usable[j]))
        else:
            out = self._hover(centers, half, int(prim[0]))
        t4 = time.perf_counter()
        out.candidates, out.candidate_cost = prim, cand_cost
        out.latency_ms = {"preprocess": 1e3 * (t1 - t0), "network": 1e3 * (t2 - t1), "optimisation": 1e3 * (t3 - t2),
                          "selection": 1e3 * (t4 - t3), "total": 1e3 * (t4 - t0)}
        return out

    def _spline(self, head: np.ndarray, centers: np.ndarray):
        """Unconstrained minimum-jerk MINCO through the cube centres at the piece ends (k = 1 candidate)."""
        from e2eplan.opt import warm_start
        from e2eplan.traj import minco

        tail = np.stack([centers[-1], np.zeros(3), np.zeros(3)])
        q0, T0 = warm_start(head[None], tail[None], centers[None], self.pieces, self.options)
        T, q = np.asarray(T0, dtype=np.float64).reshape(1, self.pieces), q0[0]
        try:
            c = minco.coefficients(head, tail, q, T[0])
            e = float(minco.energy(c, T[0]))
        except (ValueError, np.linalg.LinAlgError):
            c, e = np.full((self.pieces, 6, 3), np.nan), np.nan
        cost = e + self.rho * float(T.sum())
        ok = np.array([np.isfinite(cost)])
        return c[None], T, np.array([cost]), np.array([e]), ok

    def _hover(self, centers: np.ndarray, half: np.ndarray, primitive: int) -> PlanOutcome:
        """A finite, flagged stand-in when no candidate is finite: stay at the origin for 1 s per piece."""
        return PlanOutcome(coeffs=np.zeros((self.pieces, 6, 3)), durations=np.ones(self.pieces),
                           cube_center=np.nan_to_num(centers[0]), cube_half=np.nan_to_num(half[0]),
                           primitive=primitive, cost=float("inf"), energy=0.0, ok=False)
