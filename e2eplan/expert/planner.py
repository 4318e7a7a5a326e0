"""The expert: one replanning step of the classical corridor planner, and receding-horizon episodes.

A step (DESIGN §4), from the reached state (p, v, a) towards a local goal:

1. the local goal, if its grid cell is occupied, moves to the nearest free cell within
   ``goal_push_radius`` (``goal_blocked`` when none);
2. A* from the start cell to the goal cell on the inflated grid, inside a window around both
   (``no_path``); a start in an occupied cell (possible: the grid is more conservative than the
   drone radius) starts from the nearest free cell within two cells (``start_blocked``);
3. line-of-sight shortening, rasterised back to a face-connected chain of free cells;
4. boxes along the chain (``corridor_too_long`` when more than Nλ + 1 boxes;
   ``corridor_unsafe`` if a box fails the exact check — never expected, the grid is conservative);
5. the constraint points' boxes (:func:`~e2eplan.expert.corridor.assign_points`) and MINCO inside
   them with tail (local goal, 0, 0) (``not_converged``; with ``strict_corridor``,
   ``infeasible`` when the solver's own dense check — every sample between two constraint
   points inside one of their two boxes — exceeds its feasibility tolerance);
6. verification (:mod:`e2eplan.expert.verify`: ``continuity``, ``outside_boxes``, ``limits``,
   ``collision``).

An episode starts at rest at a random point of a random map edge and must reach a random point
of the opposite edge. Each step plans to the local goal at distance D (``common.horizon``)
towards the global goal, or to the global goal itself once it is within D; the episode is
**reached** when a plan to the global goal is verified. Otherwise the state at
``replan_interval`` along the trajectory (or its end) starts the next step.

A failed step is counted by reason and nothing of it is recorded. Fallback (as a real vehicle
would do): keep flying the last verified trajectory one more ``replan_interval`` and plan again
from there, at most ``fallback_retries`` times in a row and not beyond that trajectory's end;
then — or when the very first step fails — the episode ends. ``max_steps`` bounds the attempts
of an episode. Row ``step`` is the attempt number, so a recorded step s + k after step s starts
k · replan_interval along step s's trajectory (clipped to its end).
"""

from __future__ import annotations

import time
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from e2eplan.episodes import edge_endpoints
from e2eplan.expert.config import RecordExpertsConfig
from e2eplan.expert.corridor import (Corridor, assign_points, box_margin, build_corridor, corridor_free,
                                     path_points)
from e2eplan.expert.grid import OccupancyGrid, nearest_free
from e2eplan.expert.search import astar, rasterize, search_window, shorten_path
from e2eplan.expert.verify import constraint_points, verify_trajectory
from e2eplan.frames import heading_of
from e2eplan.geometry import World
from e2eplan.opt.config import Limits
from e2eplan.traj import poly

FAILURE_REASONS = ("start_blocked", "goal_blocked", "no_path", "corridor_too_long", "corridor_unsafe",
                   "not_converged", "infeasible", "continuity", "outside_boxes", "limits", "collision")
"""Every reason a replanning step can fail, in pipeline order."""

PHASES = ("grid", "search", "corridor", "optimisation", "verification")
"""Timed phases (seconds are reported by the benchmark, never written to an artifact)."""


@dataclass(frozen=True)
class ExpertPlannerSettings:
    """What a step of the expert's planner (and the classical planner, the same on a map) needs beyond
    the stage's own config: the ``common`` values."""

    pieces: int
    """MINCO pieces N."""
    lam: int
    """Constraint points per piece λ."""
    limits: Limits
    """Dynamic limits."""
    rho: float
    """Time weight ρ."""
    drone_radius: float
    """Radius (m) obstacles are inflated by."""
    horizon: float
    """Horizon D (m) of the local goal."""

    @property
    def n_points(self) -> int:
        return self.pieces * self.lam


@dataclass
class Step:
    """A verified trajectory of one replanning step (world frame)."""

    coeffs: np.ndarray
    """(N, 6, 3)."""
    durations: np.ndarray
    """(N,)."""
    head: np.ndarray
    """(3, 3) rows p, v, a at the start."""
    goal: np.ndarray
    """(3,) local goal (after pushing), the tail position."""
    points: np.ndarray
    """(Nλ, 3) constraint points."""
    box_center: np.ndarray
    """(Nλ, 3)."""
    box_half: np.ndarray
    """(Nλ, 3)."""
    energy: float
    """∫‖jerk‖² dt."""
    cost: float
    """Objective J."""


@dataclass
class StepOutcome:
    """A step's trajectory, or the reason it failed."""

    step: Step | None
    reason: str | None


def _add_time(timings: dict[str, float] | None, phase: str, t0: float) -> float:
    t1 = time.perf_counter()
    if timings is not None:
        timings[phase] = timings.get(phase, 0.0) + (t1 - t0)
    return t1


@dataclass
class CorridorProblem:
    """Steps 1–5 of a replanning step: the pushed goal, the path and the corridor's boxes."""

    goal: np.ndarray
    """(3,) local goal after pushing (the tail position)."""
    path: np.ndarray
    """(K, 3) int64 A* cells."""
    vertices: np.ndarray
    """(V, 3) int64 cells kept by the shortening."""
    corridor: Corridor
    """The boxes."""
    box_index: np.ndarray
    """(Nλ,) box of each constraint point."""

    @property
    def centers(self) -> np.ndarray:
        """(Nλ, 3) centre of each constraint point's box."""
        return self.corridor.center[self.box_index]

    @property
    def halves(self) -> np.ndarray:
        """(Nλ, 3) half extents of each constraint point's box."""
        return self.corridor.half[self.box_index]


def corridor_problem(world: World | None, grid: OccupancyGrid, cfg: RecordExpertsConfig, settings: ExpertPlannerSettings,
                     p_start: np.ndarray, local_goal: np.ndarray,
                     timings: dict[str, float] | None = None) -> CorridorProblem | str:
    """Goal pushing, search, shortening and corridor from ``p_start`` (3,) to ``local_goal`` (3,)
    (world) → the problem, or the failure reason (a string of :data:`FAILURE_REASONS`).

    ``world`` None (a planner that knows only its own map, e2eplan.sim's classical planner)
    skips the exact check of the boxes against the true obstacles (``corridor_unsafe``)."""
    t = time.perf_counter()
    start = grid.cell_of(p_start)
    if not grid.is_free(start):
        start = nearest_free(grid, p_start, 2.0 * grid.resolution)
        if start is None:
            _add_time(timings, "search", t)
            return "start_blocked"
    goal_cell = grid.cell_of(local_goal)
    goal = np.asarray(local_goal, dtype=np.float64).copy()
    if not grid.is_free(goal_cell):
        goal_cell = nearest_free(grid, local_goal, cfg.goal_push_radius)
        if goal_cell is None:
            _add_time(timings, "search", t)
            return "goal_blocked"
        goal = grid.center_of(goal_cell)
    lo, hi = search_window(grid, start, goal_cell, cfg.search_margin)
    found = astar(grid.occ, start, goal_cell, lo, hi, grid.resolution)
    if not found.found:
        _add_time(timings, "search", t)
        return "no_path"
    vertices = found.path[shorten_path(grid.occ, found.path)]
    t = _add_time(timings, "search", t)

    chain, _ = rasterize(vertices)
    corridor = build_corridor(grid, chain, cfg.box_max_half)
    if len(corridor) > settings.n_points + 1:
        _add_time(timings, "corridor", t)
        return "corridor_too_long"
    if world is not None and not np.all(corridor_free(world, corridor, settings.drone_radius)):
        _add_time(timings, "corridor", t)
        return "corridor_unsafe"
    polyline = grid.center_of(vertices)
    polyline[0], polyline[-1] = p_start, goal
    points = path_points(polyline, settings.n_points)
    index = assign_points(box_margin(points, corridor.center, corridor.half))
    _add_time(timings, "corridor", t)
    return CorridorProblem(goal=goal, path=found.path, vertices=vertices, corridor=corridor, box_index=index)


def plan_step(world: World, grid: OccupancyGrid, cfg: RecordExpertsConfig, settings: ExpertPlannerSettings,
              head: np.ndarray, local_goal: np.ndarray, timings: dict[str, float] | None = None) -> StepOutcome:
    """One replanning step from ``head`` (3, 3) rows p, v, a towards ``local_goal`` (3,) (world)."""
    from e2eplan.opt import plan_in_cubes

    problem = corridor_problem(world, grid, cfg, settings, head[0], local_goal, timings)
    if isinstance(problem, str):
        return StepOutcome(None, problem)
    centers, halves = problem.centers, problem.halves
    t = time.perf_counter()
    tail = np.zeros((3, 3))
    tail[0] = problem.goal
    plan = plan_in_cubes(head, tail, centers, halves, settings.limits, rho=settings.rho,
                         options=cfg.solver, pieces=settings.pieces)
    t = _add_time(timings, "optimisation", t)
    if not plan.converged:
        return StepOutcome(None, "not_converged")
    if cfg.strict_corridor and not plan.feasible:
        return StepOutcome(None, "infeasible")
    reason = verify_trajectory(world, plan.coeffs, plan.T, head, tail, centers, halves, settings.limits,
                               lam=settings.lam, drone_radius=settings.drone_radius, samples=cfg.verify_samples,
                               box_tol=cfg.box_tol, limit_tol=cfg.limit_tol, continuity_tol=cfg.continuity_tol)
    _add_time(timings, "verification", t)
    if reason is not None:
        return StepOutcome(None, reason)
    step = Step(coeffs=plan.coeffs, durations=plan.T, head=np.array(head, dtype=np.float64), goal=problem.goal,
                points=constraint_points(plan.coeffs, plan.T, settings.lam), box_center=centers, box_half=halves,
                energy=float(plan.energy), cost=float(plan.cost))
    return StepOutcome(step, None)


def episode_endpoints(world: World, grid: OccupancyGrid, cfg: RecordExpertsConfig,
                      rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Start and global goal (3,) each: :func:`e2eplan.episodes.edge_endpoints` (a random edge,
    the opposite edge) with ``cfg``'s edge offset and start heights and the grid's clearance."""
    return edge_endpoints(world.size, cfg.edge_offset, cfg.start_height, grid.threshold, grid.resolution, rng)


@dataclass
class EpisodeResult:
    """What one episode produced."""

    steps: list[Step] = field(default_factory=list)
    """Verified trajectories in order."""
    step_index: list[int] = field(default_factory=list)
    """Replanning step (attempt number, failed attempts included) of each verified trajectory."""
    start_yaw: list[float] = field(default_factory=list)
    """Heading of the planning frame at each recorded step."""
    local_goal: list[np.ndarray] = field(default_factory=list)
    """(3,) local goal each recorded step planned towards (before pushing to free space)."""
    failures: Counter = field(default_factory=Counter)
    """Failed steps by reason (at most one: a failure ends the episode)."""
    attempted: int = 0
    """Replanning steps tried."""
    reached: bool = False
    """A verified plan reached the global goal."""
    start: np.ndarray | None = None
    """(3,) start position."""
    global_goal: np.ndarray | None = None
    """(3,) global goal."""


def episode_seed(seed: int, world_index: int, episode_index: int) -> np.random.SeedSequence:
    """The seed sequence of episode ``episode_index`` of world ``world_index``."""
    return np.random.SeedSequence([int(seed), int(world_index), int(episode_index)])


def record_expert_episode(world: World, grid: OccupancyGrid, cfg: RecordExpertsConfig, settings: ExpertPlannerSettings,
                world_index: int, episode_index: int, timings: dict[str, float] | None = None) -> EpisodeResult:
    """Fly one receding-horizon episode (see the module docstring); deterministic in its seed."""
    rng = np.random.default_rng(episode_seed(cfg.seed, world_index, episode_index))
    start, goal = episode_endpoints(world, grid, cfg, rng)
    out = EpisodeResult(start=start, global_goal=goal)
    head = np.zeros((3, 3))
    head[0] = start
    prev: Step | None = None
    t_prev = 0.0  # time along ``prev`` at which ``head`` was taken
    retries = 0
    for attempt in range(cfg.max_steps):
        out.attempted += 1
        p = head[0]
        to_goal = goal - p
        dist = float(np.linalg.norm(to_goal))
        final = dist <= settings.horizon
        local = goal if final else p + settings.horizon * to_goal / dist
        result = plan_step(world, grid, cfg, settings, head, local, timings)
        if result.step is None:
            out.failures[result.reason] += 1
            if prev is None or retries >= cfg.fallback_retries or t_prev >= float(prev.durations.sum()):
                break
            retries += 1
            t_prev, head = _advance(prev, t_prev + cfg.replan_interval)
            continue
        step = result.step
        retries = 0
        out.steps.append(step)
        out.step_index.append(attempt)
        out.start_yaw.append(heading_of(head[1], to_goal))
        out.local_goal.append(np.asarray(local, dtype=np.float64).copy())
        if final:
            out.reached = True
            break
        prev = step
        t_prev, head = _advance(step, cfg.replan_interval)
    return out


def _advance(step: Step, t: float) -> tuple[float, np.ndarray]:
    """The state (3, 3) rows p, v, a at time t along a trajectory (clipped to its end) and that time."""
    t = min(float(t), float(step.durations.sum()))
    return t, np.stack([poly.evaluate(step.coeffs, step.durations, np.array(t), k) for k in range(3)])
