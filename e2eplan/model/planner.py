"""``LearnedPlanner``: depth image + state + goal → a flyable trajectory (DESIGN §7, §9, §12).

Order of one ``plan`` call, each step timed into ``latency_ms``:

1. *preprocess*: the inputs checked (:func:`check_depth`, :func:`check_state`) and turned into
   float32 tensors (non-finite depth reads as no return);
2. *network*: encoder, primitive logits, the top-k primitives' corridors in one batch (``backend``
   torch: the network itself; onnxruntime: its ONNX graph, exported in memory, again when the
   network's weights change);
3. *optimisation*: the k corridors — and, when the goal is closer than the horizon, one
   **arrival** corridor that ends at rest at the goal itself (straight cubes of the network's
   largest half side from the origin to the goal) — in one call of the fast batched solver
   (:func:`e2eplan.opt.plan_in_cubes_batch`, numba L-BFGS, no polish, no autograd); with
   ``optimize=False`` instead the top-1 cube centres at the piece ends are joined by the
   unconstrained minimum-jerk MINCO (durations from the solver's warm start) — a baseline like
   iPlanner's spline through network points;
4. *gate* (when the planner has a :class:`~e2eplan.model.gate.DepthGate`): every candidate checked
   against the depth image it was planned from (map-free: inflated samples in front of the
   measured depth; unknown near the camera is unsafe);
5. *selection*: the arrival corridor when it converged, is feasible and passed the gate (the cost
   J = energy + ρΣT does not ask a candidate to reach the goal, and a library corridor that passes
   the goal by is often cheaper than stopping on it: in val-world flights the vehicle then circled
   the goal for a minute); else the lowest-cost candidate that converged, is feasible and passed the gate. When
   none did and ``fallback_k`` > 0, the network's next primitives (its corridor head ran on them
   in step 2, one batch) are optimised and gated ``top_k`` at a time, in the network's ranking,
   until a batch holds one that flies or ``fallback_k`` are spent: the network's own ranking,
   further down, instead of braking while a usable corridor is ranked 6th, and no more solves
   than it takes. ``latency_ms`` adds every batch to *optimisation* and *gate* (the gate's image
   setup included).

Boundary states (DESIGN §8): head (0, v, a) in the planning frame, tail (last cube centre, 0, 0)
(the goal for the arrival corridor). Never NaN: when no candidate is usable the result has
``ok = False``, a ``reason`` ('not_converged', 'gate', 'invalid_state') and a finite trajectory
(the lowest-cost finite candidate, else hovering at the origin).
"""

from __future__ import annotations

import dataclasses
import numbers
import os
import time
from dataclasses import dataclass, field

import numpy as np
import torch

from e2eplan.model.inputs import MAX_DEPTH_M, MM_PER_M, check_depth, check_state  # noqa: F401 (re-exported)
from e2eplan.model.network import PlannerNet
from e2eplan.opt.config import DEFAULT_RHO, Limits, SolverOptions

ARRIVAL = -2
"""``primitive`` of the arrival candidate (no primitive of the library)."""

REASONS = ("", "not_converged", "gate", "invalid_state")
"""Why a plan is not ok ('' when it is)."""


INFERENCE_TOL = 3.0e-4
"""Stopping tolerance of inference and validation: converged when ‖∇J‖∞ ≤ tol·max(1, |J|) or J fell
by less than tol·max(1, |J|) over ``past`` iterations. Measured on 200 val images of the default
pipeline's joint model (top-5 + fallback): against the solver's default 1e-5, the median iterations
per candidate fall from 68 to 36 while the share of plans that fly (0.960), the share of usable
candidates (0.798 → 0.799), the mean cost of the chosen plan (52.38 → 52.29) and the dense
violations (98.1 % ≤ 1 cm, all ≤ 2 cm) stay; the feasibility test after the solve is unchanged."""


def inference_options() -> SolverOptions:
    """Solver options of inference and validation: the layer's objective (so the network plans at
    test time with the penalties it was trained through), stopping at :data:`INFERENCE_TOL`
    (≤ 300 iterations) instead of the layer's tight 1e-7 that only the implicit derivative needs."""
    from e2eplan.opt.layer import default_layer_options

    base = SolverOptions()
    return dataclasses.replace(default_layer_options(), grad_tol=INFERENCE_TOL, rel_cost_tol=INFERENCE_TOL,
                               max_iterations=base.max_iterations)


BACKENDS = ("torch", "onnxruntime")
"""Runtimes of the planner's network step: the torch network itself, or its ONNX graph in ONNX
Runtime (:mod:`e2eplan.model.onnx`; the same outputs to 1e-5, one thread)."""


def resolve_backend(backend: str | None) -> str:
    """A ``backend`` argument → one of :data:`BACKENDS`: None picks onnxruntime when it (and onnx,
    for the export) can be imported, else torch; anything else raises ValueError, and
    'onnxruntime' without those packages ImportError naming the extra to install."""
    from e2eplan.model.onnx import onnx_available

    if backend is None:
        return "onnxruntime" if onnx_available() else "torch"
    if not isinstance(backend, str) or backend not in BACKENDS:
        raise ValueError(f"backend must be one of {', '.join(BACKENDS)} or None, got {backend!r}")
    if backend == "onnxruntime" and not onnx_available():
        raise ImportError("backend 'onnxruntime' needs the onnx and onnxruntime packages: pip install 'e2eplan[onnx]'")
    return backend


def level_camera_pose() -> tuple[np.ndarray, np.ndarray]:
    """(R, t) of a level camera at the planning origin: p_optical = R @ p_plan + t."""
    from e2eplan.render.camera import R_BODY_OPTICAL

    return R_BODY_OPTICAL.T.copy(), np.zeros(3)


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
    """The chosen primitive (index into the library; :data:`ARRIVAL` for the arrival corridor)."""
    cost: float
    """Objective J of the optimised trajectory (energy + ρΣT for optimize=False); inf when nothing finite came out."""
    energy: float
    """∫‖jerk‖² dt of the trajectory."""
    ok: bool
    """The trajectory converged, is feasible (finite, for optimize=False) and passed the gate."""
    reason: str = ""
    """Why not ok: one of :data:`REASONS`."""
    safe_until: float = 0.0
    """Local time (s) up to which the gate verified the returned trajectory (its end when safe;
    the end as well when the planner has no gate)."""
    latency_ms: dict[str, float] = field(default_factory=dict)
    """preprocess, network, optimisation, gate, selection, total (ms)."""
    candidates: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    """(k,) the primitives tried, most likely first (then :data:`ARRIVAL` when tried)."""
    candidate_cost: np.ndarray = field(default_factory=lambda: np.zeros(0))
    """(k,) their costs (inf where not usable)."""
    gate_safe: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    """(k,) which candidates passed the gate (all True without a gate)."""


class LearnedPlanner:
    """The trained network plus the embedded optimiser and the run-time gate; ``plan`` is the entry
    point (DESIGN §12)."""

    def __init__(self, net: PlannerNet, *, top_k: int = 3, optimize: bool = True, pieces: int = 4, lam: int = 5,
                 limits: Limits | None = None, rho: float = DEFAULT_RHO, options: SolverOptions | None = None,
                 horizon: float = 8.0, gate=None, arrival: bool = True, fallback_k: int = 0, backend: str | None = None,
                 screen_fallback: bool = False) -> None:
        if isinstance(top_k, bool) or not isinstance(top_k, numbers.Integral) or top_k < 1:
            raise ValueError(f"top_k must be an integer >= 1, got {top_k!r}")
        if isinstance(fallback_k, bool) or not isinstance(fallback_k, numbers.Integral) or fallback_k < 0:
            raise ValueError(f"fallback_k must be an integer >= 0, got {fallback_k!r}")
        for name, flag in (("optimize", optimize), ("arrival", arrival), ("screen_fallback", screen_fallback)):
            if not isinstance(flag, (bool, np.bool_)):
                raise ValueError(f"{name} must be True or False, got {flag!r}")
        if pieces * lam != net.arch.n_points:
            raise ValueError(f"pieces*lam = {pieces * lam} does not match the network's Nλ = {net.arch.n_points}")
        if not (np.isfinite(horizon) and horizon > 0):
            raise ValueError(f"horizon must be > 0, got {horizon!r}")
        self.backend = resolve_backend(backend)
        self.net = net.eval()
        self._ort = None
        if self.backend == "onnxruntime":  # the network exported in memory (again whenever its weights change)
            from e2eplan.model.onnx import OrtMirror

            self._ort = OrtMirror(self.net)
        self.top_k, self.optimize, self.arrival = int(top_k), bool(optimize), bool(arrival)
        self.fallback_k = int(fallback_k)
        self.screen_fallback = bool(screen_fallback)
        self.pieces, self.lam = int(pieces), int(lam)
        self.limits = Limits() if limits is None else limits
        self.rho = float(rho)
        self.options = inference_options() if options is None else options
        self.horizon = float(horizon)
        self.gate = gate
        self._level = level_camera_pose()

    @classmethod
    def from_files(cls, model_h5: str | os.PathLike, primitives_h5: str | os.PathLike, top_k: int = 3, optimize: bool = True,
                   gate: bool = True, backend: str | None = None) -> "LearnedPlanner":
        """Load a model file and check it against the primitive library (K, Nλ and the primitives themselves).

        The objective (pieces, λ, limits, ρ) and the horizon are the ones the model was trained
        with (its stored config); ``gate`` builds a :class:`~e2eplan.model.gate.DepthGate` for the
        model's camera and ``common.drone_radius``; ``backend`` as the constructor's.
        """
        from e2eplan.artifacts import require_same_library
        from e2eplan.model.io import load_trained
        from e2eplan.primitives.io import read_primitives

        net, _, common = load_trained(model_h5)
        lib = read_primitives(primitives_h5)
        require_same_library(model_h5, "the model", net.primitives.numpy(), primitives_h5, lib.primitives)
        return cls(net, top_k=top_k, optimize=optimize, pieces=common.pieces, lam=common.lam, limits=common.limits,
                   rho=common.rho, horizon=common.horizon, gate=make_gate(common) if gate else None, backend=backend)

    # ------------------------------------------------------------------ plan

    def plan(self, depth: np.ndarray, velocity: np.ndarray, acceleration: np.ndarray, goal: np.ndarray, *,
             camera_pose: tuple[np.ndarray, np.ndarray] | None = None) -> PlanOutcome:
        """depth (H, W) metres (float) or millimetres (unsigned int), velocity, acceleration, goal
        (3,) planning frame → :class:`PlanOutcome`. ``camera_pose`` = (R (3, 3), t (3,)) maps the
        planning frame into the optical frame of the camera that took ``depth`` (None: a level
        camera at the planning origin). A non-finite state gives ``ok=False``, reason
        'invalid_state', never a plan; a wrong shape or dtype raises ValueError."""
        t0 = time.perf_counter()
        d = check_depth(depth, (self.net.arch.height, self.net.arch.width))
        state = check_state(velocity, acceleration, goal)
        if state is None:
            out = self._hover(None, None, -1)
            out.reason = "invalid_state"
            out.latency_ms = {"preprocess": 1e3 * (time.perf_counter() - t0), "network": 0.0, "optimisation": 0.0,
                              "gate": 0.0, "selection": 0.0, "total": 1e3 * (time.perf_counter() - t0)}
            return out
        R, t_cam = self._level if camera_pose is None else (np.asarray(camera_pose[0], np.float64), np.asarray(camera_pose[1], np.float64))
        dt = torch.from_numpy(d)[None]
        v, a, g = (torch.from_numpy(x.astype(np.float32))[None] for x in state)
        t1 = time.perf_counter()
        n_net = (self.top_k + self.fallback_k) if self.optimize else 1
        if self._ort is None:
            with torch.inference_mode():
                prim, centers, half = (x[0].numpy() for x in self.net.top_k(dt, v, a, g, n_net))
        else:
            prim, centers, half = (x[0] for x in self._ort.top_k(self.net, dt.numpy(), v.numpy(), a.numpy(), g.numpy(), n_net))
        prim, centers, half = prim.astype(np.int64), centers.astype(np.float64), half.astype(np.float64)
        t2 = time.perf_counter()
        head = np.stack([np.zeros(3), state[0], state[1]])
        if self.gate is not None:
            self.gate.set_image(d)
        image_ms = 1e3 * (time.perf_counter() - t2)
        if self.optimize:
            first = min(self.top_k, len(prim))
            rest = (prim[first:], centers[first:], half[first:])
            prim, centers, half, tail = self._with_arrival(prim[:first], centers[:first], half[:first], state[2])
            sol, ms = self._solve_and_gate(head, tail, centers, half, R, t_cam)
            if rest[0].size and self.gate is not None and self.screen_fallback and not (sol[4] & sol[6]).any():
                rest = self._unblocked(rest, R, t_cam)  # the fallback is needed: drop the corridors the image blocks
            for lo in range(0, rest[0].size, self.top_k):  # nothing flies yet: the next top_k primitives, one batch each
                if (sol[4] & sol[6]).any():
                    break
                p2, c2, h2 = (x[lo:lo + self.top_k] for x in rest)
                sol2, ms2 = self._solve_and_gate(head, rest_tails(c2), c2, h2, R, t_cam)
                sol = tuple(np.concatenate([x, y]) for x, y in zip(sol, sol2))
                prim, centers, half = np.concatenate([prim, p2]), np.concatenate([centers, c2]), np.concatenate([half, h2])
                ms = [x + y for x, y in zip(ms, ms2)]
        else:
            t_opt = time.perf_counter()
            raw = self._spline(head, centers[0])
            sol, ms = self._gate(*raw, R, t_cam, time.perf_counter() - t_opt)
        ms[1] += image_ms
        coeffs, T, cost, energy, usable, finite, safe, safe_until = sol
        cand_cost = np.where(usable & safe, cost, np.inf)
        arrival = np.flatnonzero((prim == ARRIVAL) & usable & safe)
        if arrival.size:  # the one candidate that ends on the goal, verified: it wins over cheaper corridors that pass it by
            j, reason = int(arrival[0]), ""
        elif (usable & safe).any():
            j, reason = int(np.argmin(cand_cost)), ""
        elif usable.any():
            j, reason = int(np.argmin(np.where(usable, cost, np.inf))), "gate"
        elif finite.any():
            j, reason = int(np.argmin(np.where(finite, cost, np.inf))), "not_converged"
        else:
            j, reason = -1, "not_converged"
        if j >= 0:
            out = PlanOutcome(coeffs=coeffs[j].copy(), durations=T[j].copy(), cube_center=centers[j].copy(), cube_half=half[j].copy(),
                              primitive=int(prim[j]), cost=float(cost[j]), energy=float(energy[j]), ok=reason == "",
                              reason=reason, safe_until=float(safe_until[j]))
        else:
            out = self._hover(centers, half, int(prim[0]))
            out.reason = reason
        t5 = time.perf_counter()
        out.candidates, out.candidate_cost, out.gate_safe = prim, cand_cost, safe
        total = 1e3 * (t5 - t0)
        out.latency_ms = {"preprocess": 1e3 * (t1 - t0), "network": 1e3 * (t2 - t1), "optimisation": ms[0], "gate": ms[1],
                          "selection": max(total - 1e3 * (t2 - t0) - ms[0] - ms[1], 0.0), "total": total}
        return out

    def _unblocked(self, rest, R, t_cam):
        """The fallback's corridors (primitives (m,), centres (m, Nλ, 3), half (m, Nλ)) less those
        with a cube centre the depth image shows BLOCKED for the drone's sphere (the gate's own
        rule, one look-up per centre), in the network's ranking."""
        from e2eplan.model.gate import BLOCKED

        p_optical = np.einsum("ij,knj->kni", R, rest[1]) + t_cam
        keep = ~(self.gate.sample_status(p_optical) == BLOCKED).any(axis=1)
        return tuple(x[keep] for x in rest)

    def _solve_and_gate(self, head, tail, centers, half, R, t_cam):
        """k corridors (centres (k, Nλ, 3), half (k, Nλ), tails (k, 3, 3)) from ``head`` in one batched
        solve, then the gate → ((coeffs, T, cost, energy, usable, finite, safe, safe_until), [ms optimisation, ms gate])."""
        from e2eplan.opt import plan_in_cubes_batch

        t0 = time.perf_counter()
        k = centers.shape[0]
        res = plan_in_cubes_batch(np.repeat(head[None], k, 0), tail, centers, half, self.limits, rho=self.rho,
                                  options=self.options, pieces=self.pieces)
        return self._gate(res.coeffs, res.T, res.cost, res.energy, res.ok, R, t_cam, time.perf_counter() - t0)

    def _gate(self, coeffs, T, cost, energy, ok, R, t_cam, opt_s: float):
        """Usable (converged, feasible, finite) and gate-safe flags of k solved candidates (the gate's
        image set by the caller) → ((coeffs, T, cost, energy, usable, finite, safe, safe_until), [ms, ms])."""
        t0 = time.perf_counter()
        k = coeffs.shape[0]
        finite = np.isfinite(cost) & np.isfinite(coeffs.reshape(k, -1)).all(1) & np.isfinite(T).all(1) & (T > 0).all(1)
        usable = ok & finite
        if self.gate is not None and finite.any():
            cf = np.where(finite[:, None, None, None], coeffs, 0.0)
            Tf = np.where(finite[:, None], T, 1.0)
            g_res = self.gate.check(cf, Tf, R, t_cam)
            safe, safe_until = np.asarray(g_res.safe, bool) & finite, np.where(finite, g_res.safe_until, 0.0)
        else:
            safe, safe_until = finite.copy(), np.where(finite, np.where(np.isfinite(T), T, 0.0).sum(1), 0.0)
        return (coeffs, T, cost, energy, usable, finite, safe, safe_until), [1e3 * opt_s, 1e3 * (time.perf_counter() - t0)]

    def _with_arrival(self, prim, centers, half, goal):
        """The network's k corridors (tails None: their last centres) plus, when the goal is closer
        than the horizon, the arrival corridor: Nλ straight cubes of half side h_max from the origin
        to the goal, tail (goal, 0, 0). → primitives (k',), centres (k', Nλ, 3), half (k', Nλ), tails (k', 3, 3)."""
        n = centers.shape[1]
        tail = rest_tails(centers)
        dist = float(np.linalg.norm(goal))
        if not self.arrival or dist >= self.horizon * (1.0 - 1e-6):
            return prim, centers, half, tail
        s = np.arange(1, n + 1, dtype=np.float64) / n
        c_arr = s[:, None] * goal[None]
        h_arr = np.full(n, float(self.net.arch.network.h_max))
        t_arr = np.zeros((1, 3, 3))
        t_arr[0, 0] = goal
        return (np.append(prim, ARRIVAL), np.concatenate([centers, c_arr[None]]), np.concatenate([half, h_arr[None]]),
                np.concatenate([tail, t_arr]))

    def _spline(self, head: np.ndarray, centers: np.ndarray):
        """Unconstrained minimum-jerk MINCO through the cube centres at the piece ends (k = 1 candidate)."""
        from e2eplan.opt import warm_start
        from e2eplan.traj import minco

        tail = rest_tails(centers[None])[0]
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

    def _hover(self, centers: np.ndarray | None, half: np.ndarray | None, primitive: int) -> PlanOutcome:
        """A finite, flagged stand-in when no candidate is finite: stay at the origin for 1 s per piece."""
        n = self.net.arch.n_points
        c = np.zeros((n, 3)) if centers is None else np.nan_to_num(centers[0])
        h = np.zeros(n) if half is None else np.nan_to_num(half[0])
        return PlanOutcome(coeffs=np.zeros((self.pieces, 6, 3)), durations=np.ones(self.pieces), cube_center=c, cube_half=h,
                           primitive=primitive, cost=float("inf"), energy=0.0, ok=False)


def rest_tails(centers: np.ndarray) -> np.ndarray:
    """Tail states of corridors that end at rest in their last cube: centres (k, Nλ, 3) → tails
    (k, 3, 3), rows position (the last centre), velocity 0, acceleration 0."""
    tail = np.zeros((centers.shape[0], 3, 3))
    tail[:, 0] = centers[:, -1]
    return tail


def blind_radius(camera, radius: float) -> float:
    """Distance (m) from the camera within which even a sphere of ``radius`` straight ahead cannot
    lie wholly inside the view: r / sin(½·min(hfov, vfov)) (0.49 m for the default camera and
    r = 0.25 m). The gate cannot verify anything closer from one image, so closer samples count as
    the vehicle's own place (it flew through them under the previous verified plan)."""
    import math

    half = 0.5 * math.radians(min(camera.hfov_deg, camera.vfov_deg))
    return float(radius) / math.sin(half)


def make_gate(common, **settings):
    """The :class:`~e2eplan.model.gate.DepthGate` of a model's ``common`` config: its camera, its
    drone radius, ``self_radius`` 5 % beyond :func:`blind_radius`; ``settings`` override."""
    from e2eplan.model.gate import DepthGate, GateSettings

    r = float(common.drone_radius)
    kw = {"radius": r, "self_radius": max(0.3, 1.05 * blind_radius(common.camera, r)), **settings}
    return DepthGate(common.camera, GateSettings(**kw))
