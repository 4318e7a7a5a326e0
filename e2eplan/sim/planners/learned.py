"""Adapter from a planning-frame planner (the model's ``LearnedPlanner``, DESIGN §12) to the loop's
:class:`~e2eplan.sim.planners.base.Planner` protocol.

The wrapped object needs ``plan(depth (H, W) m, velocity (3,), acceleration (3,), goal (3,))``, all
in the planning frame, returning a result with ``coeffs`` (N, 6, 3), ``durations`` (N,), ``ok``
and ``latency_ms`` (dict with ``total``). Per call the adapter takes the local goal at the horizon
(the expert's rule), moves the state and that goal into the call's planning frame
(state.position, state.yaw), and moves the trajectory back to the world. The objective is
energy + ρΣT of the returned trajectory. No map: a kept trajectory is flown while it lasts.
The bench wires the model (``LearnedPlanner.from_files``); this module imports nothing of it.
"""

from __future__ import annotations

import time

import numpy as np

from e2eplan.sim.planners.base import (PlanOutcome, PlannerBase, VehicleState, local_goal, state_in_planning,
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
