"""The classical planner: a map fused from the depth images, then the expert's search, corridor
and MINCO — the mapping pipeline the paper argues against (DESIGN §9).

One call (:meth:`ClassicalPlanner.plan`), parts timed separately:

- ``map``: fuse the depth image into the :class:`~e2eplan.sim.planners.voxel_map.VoxelMap`
  (ray-cast clearing, incremental inflation by the drone radius);
- ``search``, ``corridor``: :func:`e2eplan.expert.planner.corridor_problem` on the map's grid
  (goal pushing, A*, shortening, boxes, constraint points' boxes) towards the local goal at the
  horizon (the expert's rule), without the exact-geometry check the expert has (no ground truth);
- ``optimisation``: :func:`e2eplan.opt.plan_in_cubes` with the expert's solver options;
- ``verification``: converged; the dynamic limits at dense samples
  (:func:`e2eplan.expert.verify.limit_violation`, the expert's tolerance); every sample
  ``check_dt`` apart (but those within two voxels of the start, which may lie in a blocked cell)
  at least drone_radius + margin from every observed surface point, the ground and the ceiling
  (``collision``; :meth:`~e2eplan.sim.planners.voxel_map.VoxelMap.points_clear` — less conservative
  than the search grid's inflation, which also covers the cell's own extent).

Search, corridor and solver settings are ``record_experts``' (the same planner as the expert's,
on a map instead of the world); the map's are ``sim.classical``.
"""

from __future__ import annotations

import time

import numpy as np

from e2eplan.expert.config import RecordExpertsConfig
from e2eplan.expert.planner import ExpertPlannerSettings, corridor_problem
from e2eplan.expert.verify import dense_samples, limit_violation
from e2eplan.render.camera import Camera
from e2eplan.sim.config import ClassicalConfig
from e2eplan.sim.planners.base import (
    LoopPlannerBase,
    ReplanOutcome,
    Stopwatch,
    Trajectory,
    VehicleState,
    local_goal,
)
from e2eplan.sim.planners.voxel_map import VoxelMap

PARTS = ("map", "search", "corridor", "optimisation", "verification")
"""Latency parts of a classical call, in pipeline order."""


class ClassicalPlanner(LoopPlannerBase):
    """Map → search → corridor → MINCO (see the module docstring)."""

    name = "classical"
    parts = PARTS

    def __init__(self, settings: ExpertPlannerSettings, expert: RecordExpertsConfig, config: ClassicalConfig,
                 camera: Camera) -> None:
        self.settings = settings
        self.expert = expert
        self.config = config
        self.camera = camera
        self.map: VoxelMap | None = None

    def reset(self, world_size: np.ndarray) -> None:
        c = self.config
        self.map = VoxelMap(world_size, c.resolution, self.settings.drone_radius, c.margin, self.camera,
                            max_range=c.max_range, pixel_stride=c.pixel_stride,
                            log_odds=(c.log_odds_hit, c.log_odds_miss, c.log_odds_min, c.log_odds_max))

    def _map(self) -> VoxelMap:
        if self.map is None:
            raise RuntimeError("ClassicalPlanner.reset(world_size) must be called before use")
        return self.map

    def observe(self, depth: np.ndarray, state: VehicleState) -> None:
        self._map().fuse(depth, state.camera_position, state.camera_quaternion)

    def safe_until(self, trajectory: Trajectory, t_from: float) -> float:
        """The map check of the rest of ``trajectory`` (samples ``check_dt`` apart from t_from, the
        end included, as :meth:`_clear`): its end when every sample is clear, else the time of the
        last sample before the first unsafe one (t_from when that is the first)."""
        if t_from >= trajectory.t_end:
            return float(t_from)
        points = trajectory.samples(t_from, self.config.check_dt)
        start = trajectory.at(t_from)
        if self._clear(points, start):
            return trajectory.t_end
        # a prefix of clear samples stays clear when shortened: bisect for the longest one
        lo, hi = 0, points.shape[0] - 1  # points[:lo + 1] clear (lo = 0: the start is exempt), points[:hi + 1] not
        while hi - lo > 1:
            mid = (lo + hi) // 2
            if self._clear(points[: mid + 1], start):
                lo = mid
            else:
                hi = mid
        t0 = min(max(t_from, trajectory.t0), trajectory.t_end)
        return float(min(t0 + lo * self.config.check_dt, trajectory.t_end))

    def trajectory_safe(self, trajectory: Trajectory, t_from: float) -> bool:
        return t_from < trajectory.t_end and self.safe_until(trajectory, t_from) >= trajectory.t_end

    def _clear(self, points: np.ndarray, start: np.ndarray) -> bool:
        """The map check of trajectory samples (P, 3): those farther than two voxels from ``start``
        keep drone_radius + margin from everything observed (:meth:`VoxelMap.points_clear`)."""
        vmap = self._map()
        away = np.linalg.norm(points - start, axis=1) > 2.0 * vmap.resolution
        return vmap.points_clear(points[away], self.settings.drone_radius + self.config.margin)

    def plan(self, depth: np.ndarray, state: VehicleState, goal: np.ndarray) -> ReplanOutcome:
        from e2eplan.opt import plan_in_cubes

        watch = Stopwatch()
        vmap = self._map()
        t = time.perf_counter()
        vmap.fuse(depth, state.camera_position, state.camera_quaternion)
        watch.add("map", time.perf_counter() - t)
        st = self.settings
        target, _ = local_goal(state.position, goal, st.horizon)
        seconds: dict[str, float] = {}
        problem = corridor_problem(None, vmap.grid, self.expert, st, state.position, target, seconds)
        for part, s in seconds.items():
            watch.add(part, s)
        if isinstance(problem, str):
            return ReplanOutcome(None, False, problem, latency_ms=watch.total())
        t = time.perf_counter()
        head = state.head
        tail = np.zeros((3, 3))
        tail[0] = problem.goal
        plan = plan_in_cubes(head, tail, problem.centers, problem.halves, st.limits, rho=st.rho,
                             options=self.expert.solver, pieces=st.pieces)
        watch.add("optimisation", time.perf_counter() - t)
        t = time.perf_counter()
        reason = None
        if not plan.converged or not (np.all(np.isfinite(plan.coeffs)) and np.all(plan.T > 0)):
            reason = "not_converged"
        elif self.expert.strict_corridor and not plan.feasible:
            reason = "infeasible"
        else:
            vel = dense_samples(plan.coeffs, plan.T, self.expert.verify_samples, 1)
            acc = dense_samples(plan.coeffs, plan.T, self.expert.verify_samples, 2)
            if limit_violation(vel, acc, st.limits) > self.expert.limit_tol:
                reason = "limits"
        traj = Trajectory(coeffs=plan.coeffs, durations=plan.T, t0=float(state.time))
        if reason is None and not self._clear(traj.samples(state.time, self.config.check_dt), state.position):
            reason = "collision"
        watch.add("verification", time.perf_counter() - t)
        if reason is not None:
            return ReplanOutcome(None, False, reason, latency_ms=watch.total())
        objective = float(plan.energy) + st.rho * float(plan.T.sum())
        return ReplanOutcome(traj, True, None, objective=float(objective), latency_ms=watch.total())
