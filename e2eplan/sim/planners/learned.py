"""Adapter from a planning-frame planner (the model's ``LearnedPlanner``, DESIGN §12) to the loop's
:class:`~e2eplan.sim.planners.base.LoopPlanner` protocol.

The wrapped object needs ``plan(depth (H, W) m, velocity (3,), acceleration (3,), goal (3,))``, all
in the planning frame, returning a result with ``coeffs`` (N, 6, 3), ``durations`` (N,), ``ok``
and ``latency_ms`` (dict with ``total``), and optionally ``reason`` and a ``camera_pose`` keyword.
Per call the adapter takes the local goal at the horizon (the expert's rule; the goal itself when
it is closer), moves the state and that goal into the call's planning frame (state.position,
state.yaw), passes ``camera_pose`` = :func:`~e2eplan.model.gate.optical_from_planning` (the image's
capture pose, the planning frame) when the wrapped ``plan`` takes it, and moves the trajectory back
to the world. A failed result's reason is the model's ('gate': no candidate passed the depth
gate; 'not_converged', 'invalid_state'), 'not_ok' when it gives none. The objective is
energy + ρΣT of the returned trajectory.

**Verification** (``safe_until``, map-free): with a :class:`~e2eplan.model.gate.DepthGate` the
adapter keeps the newest depth image and its capture pose (from ``plan`` and ``observe``) and
checks the rest of a trajectory against it, in the world frame
(:func:`~e2eplan.model.gate.optical_from_world`); a new plan of a model without a gate of its own
is checked the same way before it is returned (reason 'gate' when unsafe; the time goes to the
``gate`` latency part). Without a gate nothing is verified: a kept trajectory is flown while it
lasts (the :class:`~e2eplan.sim.planners.base.LoopPlannerBase` default).

The bench wires the model: :class:`LearnedSimPlanner` (a :class:`PlanningFrameAdapter` over
:class:`~e2eplan.model.planner.LearnedPlanner`, verifying with the model's own gate, that also logs
each call's cubes and frame, which the benchmark stores beside the rollout to tell unsafe cubes
from a trajectory that left its cubes) and :func:`learned_planner` (``e2eplan fly --planner
learned|learned-noopt --model``). ``learned`` flies the joint (w/ Opt.) model, ``learned-noopt`` the
imitation (w/o Opt.) model; both optimise their top-k corridors at inference unless
``bench.noopt_optimize`` is false for the latter. The model package is imported only when a model
(or a gate) is used.
"""

from __future__ import annotations

import dataclasses
import inspect
import os
import time
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Protocol

import numpy as np

from e2eplan.errors import ArtifactError, ConfigError
from e2eplan.sim.planners.base import (ReplanOutcome, LoopPlannerBase, PlannerKind, Trajectory, VehicleState, local_goal,
                                       state_in_planning, trajectory_from_planning)
from e2eplan.traj import minco


def takes_camera_pose(plan) -> bool:
    """Whether a ``plan`` callable accepts the ``camera_pose`` keyword (DESIGN §12's LearnedPlanner does)."""
    try:
        params = inspect.signature(plan).parameters
    except (TypeError, ValueError):
        return False
    return "camera_pose" in params


class PlanningFrameAdapter(LoopPlannerBase):
    """Wraps ``model`` (see the module docstring) as a loop planner called ``name``; ``gate`` (a
    :class:`~e2eplan.model.gate.DepthGate` or None) verifies trajectories against the newest image."""

    def __init__(self, model, *, name: str, horizon: float, rho: float,
                 parts: tuple[str, ...] = ("preprocess", "network", "optimisation", "gate", "selection"),
                 gate=None) -> None:
        self.model = model
        self.name = name
        self.horizon = float(horizon)
        self.rho = float(rho)
        self.parts = tuple(parts) + ("frames",)
        self.gate = gate
        self._pose_keyword = takes_camera_pose(model.plan)
        self._verify_new = gate is not None and getattr(model, "gate", None) is None
        self._depth: np.ndarray | None = None
        self._capture: tuple[np.ndarray, np.ndarray] | None = None
        self._gate_fresh = False

    def reset(self, world_size: np.ndarray) -> None:
        self._depth, self._capture, self._gate_fresh = None, None, False

    def _keep(self, depth: np.ndarray, state: VehicleState) -> None:
        """The newest image and its capture pose (position (3,), quaternion (4,)), for ``safe_until``."""
        self._depth = np.asarray(depth, dtype=np.float32)
        self._capture = (np.asarray(state.camera_position, dtype=np.float64), np.asarray(state.camera_quaternion, dtype=np.float64))
        self._gate_fresh = False

    def observe(self, depth: np.ndarray, state: VehicleState) -> None:
        self._keep(depth, state)

    def safe_until(self, trajectory: Trajectory, t_from: float) -> float:
        """The gate's verdict on the rest of ``trajectory`` from t_from in the newest image (world
        frame → its capture pose's optical frame); the default without a gate or an image."""
        if self.gate is None or self._depth is None or t_from >= trajectory.t_end:
            return super().safe_until(trajectory, t_from)
        from e2eplan.model.gate import optical_from_world

        if not self._gate_fresh:
            self.gate.set_image(self._depth)
            self._gate_fresh = True
        R, t = optical_from_world(*self._capture)
        res = self.gate.check(trajectory.coeffs[None], trajectory.durations[None], R, t,
                              t_from=max(float(t_from) - trajectory.t0, 0.0))
        until = trajectory.t0 + float(res.safe_until[0])
        if bool(res.safe[0]) and until >= trajectory.t_end - 1e-9:
            return trajectory.t_end
        return float(min(max(until, t_from), trajectory.t_end))

    def plan(self, depth: np.ndarray, state: VehicleState, goal: np.ndarray) -> ReplanOutcome:
        t0 = time.perf_counter()
        self._keep(depth, state)
        target, _ = local_goal(state.position, goal, self.horizon)
        v, a, g = state_in_planning(state, target)
        kwargs = {}
        if self._pose_keyword:
            from e2eplan.model.gate import optical_from_planning

            kwargs["camera_pose"] = optical_from_planning(state.camera_position, state.camera_quaternion, state.position, state.yaw)
        t1 = time.perf_counter()
        res = self.model.plan(depth, v, a, g, **kwargs)
        t2 = time.perf_counter()
        self._gate_fresh = False  # the model may have set its own image on a shared gate
        latency = {k: float(res.latency_ms.get(k, 0.0)) for k in self.parts if k != "frames"}
        ok = bool(getattr(res, "ok", False))
        reason = "" if ok else str(getattr(res, "reason", "") or "not_ok")
        coeffs = np.asarray(res.coeffs, dtype=np.float64)
        T = np.asarray(res.durations, dtype=np.float64)
        if ok and not (np.all(np.isfinite(coeffs)) and np.all(np.isfinite(T)) and np.all(T > 0)):
            ok, reason = False, "not_ok"
        traj = trajectory_from_planning(coeffs, T, state) if ok else None
        t3 = t4 = time.perf_counter()
        if traj is not None and self._verify_new:
            if self.safe_until(traj, traj.t0) < traj.t_end:
                ok, reason, traj = False, "gate", None
            t4 = time.perf_counter()
            if "gate" in latency:
                latency["gate"] += 1e3 * (t4 - t3)
        latency["frames"] = 1e3 * ((t1 - t0) + (t3 - t2))
        latency["total"] = float(res.latency_ms.get("total", 1e3 * (t2 - t1))) + latency["frames"] + 1e3 * (t4 - t3)
        if not ok:
            return ReplanOutcome(None, False, reason, latency_ms=latency)
        objective = minco.energy(coeffs, T) + self.rho * float(T.sum())
        return ReplanOutcome(traj, True, None, objective=float(objective), latency_ms=latency)


MODE_OF_KIND = {PlannerKind.LEARNED: "joint", PlannerKind.LEARNED_NOOPT: "imitation"}
"""The training mode each learned planner flies (DESIGN §9)."""


@dataclass
class CallLog:
    """What each ``plan`` call chose, row-aligned with the rollout's ``/plans`` (one row per call)."""

    cube_center: list = field(default_factory=list)
    """(Nλ, 3) per call, planning frame."""
    cube_half: list = field(default_factory=list)
    """(Nλ,) per call."""
    frame_position: list = field(default_factory=list)
    """(3,) world position of the call's planning frame."""
    frame_yaw: list = field(default_factory=list)
    """Yaw (rad) of the call's planning frame."""
    primitive: list = field(default_factory=list)
    """Chosen primitive (−1 when nothing finite came out)."""

    def arrays(self, n_points: int) -> dict[str, np.ndarray]:
        P = len(self.primitive)
        return {"cube_center": np.asarray(self.cube_center, dtype=np.float64).reshape(P, n_points, 3),
                "cube_half": np.asarray(self.cube_half, dtype=np.float64).reshape(P, n_points),
                "frame_position": np.asarray(self.frame_position, dtype=np.float64).reshape(P, 3),
                "frame_yaw": np.asarray(self.frame_yaw, dtype=np.float64).reshape(P),
                "primitive": np.asarray(self.primitive, dtype=np.int64).reshape(P)}


class _Recording:
    """The wrapped LearnedPlanner, handing each result to ``record`` on its way out."""

    def __init__(self, planner, record) -> None:
        self.planner, self.record = planner, record
        self.gate = getattr(planner, "gate", None)
        if takes_camera_pose(planner.plan):
            self.plan = self._plan_posed

    def plan(self, depth, velocity, acceleration, goal):
        res = self.planner.plan(depth, velocity, acceleration, goal)
        self.record(res)
        return res

    def _plan_posed(self, depth, velocity, acceleration, goal, *, camera_pose=None):
        res = self.planner.plan(depth, velocity, acceleration, goal, camera_pose=camera_pose)
        self.record(res)
        return res


class LearnedSimPlanner(PlanningFrameAdapter):
    """A :class:`~e2eplan.model.planner.LearnedPlanner` flown by :func:`e2eplan.sim.loop.fly`; every
    call is logged in :attr:`calls` (row-aligned with the rollout's plans)."""

    def __init__(self, planner, name: str, horizon: float) -> None:
        super().__init__(_Recording(planner, self._record), name=name, horizon=horizon, rho=planner.rho,
                         gate=getattr(planner, "gate", None))
        self.planner = planner
        self.calls = CallLog()
        self._state: VehicleState | None = None

    @property
    def n_points(self) -> int:
        return int(self.planner.net.arch.n_points)

    def reset(self, world_size: np.ndarray) -> None:
        super().reset(world_size)
        self.calls = CallLog()

    def plan(self, depth: np.ndarray, state: VehicleState, goal: np.ndarray) -> ReplanOutcome:
        self._state = state
        return super().plan(depth, state, goal)

    def _record(self, res) -> None:
        c, s = self.calls, self._state
        c.cube_center.append(np.asarray(res.cube_center, dtype=np.float64))
        c.cube_half.append(np.asarray(res.cube_half, dtype=np.float64))
        c.frame_position.append(np.asarray(s.position, dtype=np.float64).copy())
        c.frame_yaw.append(float(s.yaw))
        c.primitive.append(int(res.primitive) if np.isfinite(res.cost) else -1)


@lru_cache(maxsize=8)
def _load(model: str, mtime_ns: int):
    """(network, mode, the model's ``common`` config) of a model file (cached per path and mtime)."""
    from e2eplan.model.io import load_trained

    net, mf, common = load_trained(model)
    return net, mf.mode, common


def load_learned(model: str | os.PathLike, *, top_k: int, optimize: bool, v_max: float | None = None,
                 rho: float | None = None, gate: bool = True, fallback_k: int = 0):
    """A :class:`~e2eplan.model.planner.LearnedPlanner` from a model file, with the objective the
    model was trained with (pieces, λ, limits, ρ, horizon from its stored config), the speed limit
    replaced by ``v_max`` and the time weight by ``rho`` when given, and (``gate``) the model's
    depth gate (:func:`e2eplan.model.planner.make_gate`: its camera, its drone radius).
    → (planner, mode, common config of the model)."""
    import torch

    from e2eplan.model.planner import LearnedPlanner, make_gate

    torch.set_num_threads(1)
    path = os.fspath(model)
    net, mode, common = _load(path, os.stat(path).st_mtime_ns)
    limits = common.limits if v_max is None else dataclasses.replace(common.limits, v_max=float(v_max))
    return LearnedPlanner(net, top_k=top_k, optimize=optimize, pieces=common.pieces, lam=common.lam, limits=limits,
                          rho=common.rho if rho is None else float(rho), horizon=common.horizon,
                          gate=make_gate(common) if gate else None, fallback_k=fallback_k), mode, common


def require_mode(kind: PlannerKind, mode: str, model: str | os.PathLike) -> None:
    """Refuse a model trained in the other mode than the planner flies (one line)."""
    want = MODE_OF_KIND[kind]
    if mode != want:
        raise ArtifactError(f"{model}: planner {kind.value!r} flies a {want} model, this one was trained in {mode} mode")


class LearnedSettings(Protocol):
    """What the learned sim planners take from the run's configuration: the bench section
    (``params.bench``) passes these, the sim reads no other stage's section."""

    top_k: int
    """Primitives optimised per call."""
    fallback_k: int
    """Primitives of the one more batch when none of the top-k flies (0: none)."""
    noopt_optimize: bool
    """Whether learned-noopt optimises its corridors too."""


def learned_planner(kind: PlannerKind | str, common, settings: LearnedSettings, model: str | os.PathLike | None, *,
                    v_max: float | None = None, rho: float | None = None, gate: bool = True) -> LearnedSimPlanner:
    """The sim planner of ``kind`` (learned | learned-noopt) from a model file (``e2eplan fly``, bench):
    ``common`` the run's common section (the model's training settings are checked against it),
    ``settings`` as :class:`LearnedSettings`; ``v_max``, ``rho`` and ``gate`` as :func:`load_learned`;
    the adapter verifies with the model's gate."""
    kind = PlannerKind(kind)
    if kind not in MODE_OF_KIND:
        raise ConfigError(f"planner {kind.value!r} is not a learned planner")
    if model is None:
        raise ConfigError(f"planner {kind.value!r} needs --model model.h5")
    optimize = True if kind is PlannerKind.LEARNED else bool(settings.noopt_optimize)
    planner, mode, trained = load_learned(model, top_k=settings.top_k, optimize=optimize, v_max=v_max, rho=rho, gate=gate,
                                          fallback_k=settings.fallback_k)
    require_mode(kind, mode, model)
    from e2eplan.model.io import check_settings  # run settings the model overrides: refused unless flown at a given v_max (and its ρ)
    check_settings(trained, common, model, allow=("limits.v_max", "rho") if v_max is not None else ("rho",) if rho is not None else ())
    return LearnedSimPlanner(planner, kind.value, trained.horizon)
