"""Adapter from a planning-frame planner (the model's ``LearnedPlanner``, DESIGN §12) to the loop's
:class:`~e2eplan.sim.planners.base.Planner` protocol.

The wrapped object needs ``plan(depth (H, W) m, velocity (3,), acceleration (3,), goal (3,))``, all
in the planning frame, returning a result with ``coeffs`` (N, 6, 3), ``durations`` (N,), ``ok``
and ``latency_ms`` (dict with ``total``). Per call the adapter takes the local goal at the horizon
(the expert's rule), moves the state and that goal into the call's planning frame
(state.position, state.yaw), and moves the trajectory back to the world. The objective is
energy + ρΣT of the returned trajectory. No map: a kept trajectory is flown while it lasts.
The bench wires the model: :class:`LearnedSimPlanner` (a :class:`PlanningFramePlanner` over
:class:`~e2eplan.model.planner.LearnedPlanner` that also logs each call's cubes and frame, which the
benchmark stores beside the rollout to tell unsafe cubes from a trajectory that left its cubes) and
:func:`learned_planner` (``e2eplan fly --planner learned|learned-noopt --model``). ``learned`` flies
the joint (w/ Opt.) model, ``learned-noopt`` the imitation (w/o Opt.) model; both optimise their
top-k corridors at inference unless ``bench.noopt_optimize`` is false for the latter. The model
package is imported only when a model is loaded.
"""

from __future__ import annotations

import dataclasses
import os
import time
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from e2eplan.errors import ArtifactError, ConfigError
from e2eplan.sim.planners.base import (PlanOutcome, PlannerBase, PlannerKind, VehicleState, local_goal, state_in_planning,
                                       trajectory_from_planning)
from e2eplan.traj import minco


class PlanningFramePlanner(PlannerBase):
    """Wraps ``model`` (see the module docstring) as a loop planner called ``name``."""

    def __init__(self, model, *, name: str, horizon: float, rho: float,
                 parts: tuple[str, ...] = ("preprocess", "network", "optimisation", "selection")) -> None:
        self.model = model
        self.name = name
        self.horizon = float(horizon)
        self.rho = float(rho)
        self.parts = tuple(parts) + ("frames",)

    def plan(self, depth: np.ndarray, state: VehicleState, goal: np.ndarray) -> PlanOutcome:
        t0 = time.perf_counter()
        target, _ = local_goal(state.position, goal, self.horizon)
        v, a, g = state_in_planning(state, target)
        t1 = time.perf_counter()
        res = self.model.plan(depth, v, a, g)
        t2 = time.perf_counter()
        latency = {k: float(res.latency_ms.get(k, 0.0)) for k in self.parts if k != "frames"}
        ok = bool(getattr(res, "ok", False))
        coeffs = np.asarray(res.coeffs, dtype=np.float64)
        T = np.asarray(res.durations, dtype=np.float64)
        if ok and not (np.all(np.isfinite(coeffs)) and np.all(np.isfinite(T)) and np.all(T > 0)):
            ok = False
        traj = trajectory_from_planning(coeffs, T, state) if ok else None
        t3 = time.perf_counter()
        latency["frames"] = 1e3 * ((t1 - t0) + (t3 - t2))
        latency["total"] = float(res.latency_ms.get("total", 1e3 * (t2 - t1))) + latency["frames"]
        if not ok:
            return PlanOutcome(None, False, "not_ok", latency_ms=latency)
        objective = minco.energy(coeffs, T) + self.rho * float(T.sum())
        return PlanOutcome(traj, True, None, objective=float(objective), latency_ms=latency)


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

    def plan(self, depth, velocity, acceleration, goal):
        res = self.planner.plan(depth, velocity, acceleration, goal)
        self.record(res)
        return res


class LearnedSimPlanner(PlanningFramePlanner):
    """A :class:`~e2eplan.model.planner.LearnedPlanner` flown by :func:`e2eplan.sim.loop.fly`; every
    call is logged in :attr:`calls` (row-aligned with the rollout's plans)."""

    def __init__(self, planner, name: str, horizon: float) -> None:
        super().__init__(_Recording(planner, self._record), name=name, horizon=horizon, rho=planner.rho)
        self.planner = planner
        self.calls = CallLog()
        self._state: VehicleState | None = None

    @property
    def n_points(self) -> int:
        return int(self.planner.net.arch.n_points)

    def reset(self, world_size: np.ndarray) -> None:
        self.calls = CallLog()

    def plan(self, depth: np.ndarray, state: VehicleState, goal: np.ndarray) -> PlanOutcome:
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
    from e2eplan.train.checkpoint import load_trained

    net, mf, common = load_trained(model)
    return net, mf.mode, common


def load_learned(model: str | os.PathLike, *, top_k: int, optimize: bool, v_max: float | None = None):
    """A :class:`~e2eplan.model.planner.LearnedPlanner` from a model file, with the objective the
    model was trained with (pieces, λ, limits, ρ from its stored config), the speed limit replaced
    by ``v_max`` when given. → (planner, mode, common config of the model)."""
    import torch

    from e2eplan.model.planner import LearnedPlanner

    torch.set_num_threads(1)
    path = os.fspath(model)
    net, mode, common = _load(path, os.stat(path).st_mtime_ns)
    limits = common.limits if v_max is None else dataclasses.replace(common.limits, v_max=float(v_max))
    return LearnedPlanner(net, top_k=top_k, optimize=optimize, pieces=common.pieces, lam=common.lam,
                          limits=limits, rho=common.rho), mode, common


def require_mode(kind: PlannerKind, mode: str, model: str | os.PathLike) -> None:
    """Refuse a model trained in the other mode than the planner flies (one line)."""
    want = MODE_OF_KIND[kind]
    if mode != want:
        raise ArtifactError(f"{model}: planner {kind.value!r} flies a {want} model, this one was trained in {mode} mode")


def learned_planner(kind: PlannerKind | str, params, model: str | os.PathLike | None, *,
                    v_max: float | None = None) -> LearnedSimPlanner:
    """The sim planner of ``kind`` (learned | learned-noopt) from a model file (``e2eplan fly``, bench)."""
    kind = PlannerKind(kind)
    if kind not in MODE_OF_KIND:
        raise ConfigError(f"planner {kind.value!r} is not a learned planner")
    if model is None:
        raise ConfigError(f"planner {kind.value!r} needs --model model.h5")
    b = params.bench
    optimize = True if kind is PlannerKind.LEARNED else bool(b.noopt_optimize)
    planner, mode, common = load_learned(model, top_k=b.top_k, optimize=optimize, v_max=v_max)
    require_mode(kind, mode, model)
    return LearnedSimPlanner(planner, kind.value, common.horizon)
