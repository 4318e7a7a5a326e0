"""The closed loop (paper Table 2): seeded episodes of every planner on the test worlds.

Episodes are the same for every planner: :func:`e2eplan.sim.loop.fly` draws the start, the goal
and the camera noise from (``sim.seed``, episode seed) alone. One shard is one episode
(:func:`run_episode`, a module-level function run by :func:`e2eplan.parallel.run_shards`), and it
depends on its task only, so the rollouts do not depend on ``--workers`` or ``--scheduler`` (their
wall-clock latencies aside). Each worker runs torch on one thread.

**Where a contact or near miss comes from** (:func:`attribute`). The event is the last logged
sample for a contact, the logged sample of least clearance for a near miss (an episode without
contact whose minimum clearance is below ``bench.near_miss``, by default the planners' margin
``common.drone_radius``). At the event's time t:

- ``late``: the vehicle was not flying a fresh plan: the newest replans had failed and it flew a
  kept trajectory or a stopping one (or none had succeeded yet), or the plan it flew took longer
  than one replanning period to compute (on a vehicle it would have arrived late; the simulation
  stops time during a call);
- otherwise the tracked reference's clearance at t decides: at least ``common.drone_radius`` →
  ``tracking`` (the plan kept its margin, the body did not follow it); below it the plan was at
  fault: for a learned planner ``left_cubes`` when the reference lay outside all of the plan's
  cubes by more than ``bench.leave_tol``, else ``unsafe_cubes`` (the network's cubes let it near an
  obstacle); for the classical planner (whose corridor is not recorded) ``unsafe_plan``.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from e2eplan.bench.io import Episode
from e2eplan.frames import world_to_planning
from e2eplan.geometry import World, signed_distance
from e2eplan.sim.loop import Rollout
from e2eplan.sim.planners.base import PlannerKind


@dataclass(frozen=True)
class EpisodeTask:
    """One episode to fly (picklable)."""

    worlds: str
    """worlds.h5."""
    world: str
    """World name."""
    planner: str
    """A :class:`~e2eplan.sim.planners.base.PlannerKind` value."""
    model: str | None
    """Model file of a learned planner."""
    seed: int
    """Episode seed."""
    speed_limit: float
    """Planners' speed limit (m/s)."""
    sweep: bool
    """Part of the speed sweep only."""
    params: object
    """The resolved :class:`e2eplan.config.Params`."""


def episode_tasks(params, worlds: str, test_worlds: list[str], models: dict[str, str]) -> list[EpisodeTask]:
    """Main episodes (every planner × test world × seed at ``common.limits.v_max``), then the sweep's
    (sweep planners × speed limits other than v_max × world × the first seeds)."""
    b = params.bench
    v0 = float(params.common.limits.v_max)
    tasks = [EpisodeTask(str(worlds), w, p, models.get(p), s, v0, False, params)
             for p in b.planners for w in test_worlds for s in range(b.episodes_per_world)]
    for p in b.sweep_planners:
        for v in b.speed_limits:
            if np.isclose(v, v0) and p in b.planners and b.sweep_episodes_per_world <= b.episodes_per_world:
                continue  # the main episodes serve
            tasks += [EpisodeTask(str(worlds), w, p, models.get(p), s, float(v), True, params)
                      for w in test_worlds for s in range(b.sweep_episodes_per_world)]
    return tasks


@lru_cache(maxsize=4)
def _worlds(path: str, mtime_ns: int) -> dict[str, World]:
    from e2eplan.world.io import read_worlds

    return {r.name: r.world for r in read_worlds(path)}


def params_at_speed(params, v_max: float):
    """``params`` with the speed limit replaced (and ``bench.time_limit`` applied to the sim)."""
    c = params.common
    common = dataclasses.replace(c, limits=dataclasses.replace(c.limits, v_max=float(v_max)))
    sim = params.sim if params.bench.time_limit <= 0 else dataclasses.replace(params.sim, time_limit=params.bench.time_limit)
    return dataclasses.replace(params, common=common, sim=sim)


def make_planner(task: EpisodeTask):
    """The planner of a task at its speed limit."""
    from e2eplan.sim.stage import make_planner as sim_planner

    p = params_at_speed(task.params, task.speed_limit)
    kind = PlannerKind(task.planner)
    if kind is PlannerKind.CLASSICAL:
        return sim_planner(kind, p)
    from e2eplan.sim.planners.learned import learned_planner

    return learned_planner(kind, p, task.model, v_max=task.speed_limit)


_WARM: set[tuple[str, str | None]] = set()
"""(planner, model) already warmed up in this process."""


def warm_up(planner, world: World, params, key: tuple[str, str | None]) -> None:
    """One untimed call per process and planner, on a blank image at the world's centre, so that the
    compiled kernels (numba's disk cache, torch's first call) are loaded before the timed episode
    and its latencies are the steady state; ``fly`` resets the planner afterwards."""
    from e2eplan.frames import yaw_quaternion
    from e2eplan.sim.planners.base import VehicleState

    if key in _WARM:
        return
    cam = params.common.camera
    centre = 0.5 * np.asarray(world.size, dtype=np.float64)
    state = VehicleState(time=0.0, position=centre, velocity=np.zeros(3), acceleration=np.zeros(3),
                         quaternion=yaw_quaternion(0.0), yaw=0.0)
    planner.reset(world.size)
    planner.plan(np.full((cam.height, cam.width), cam.far), state, centre + np.array([params.common.horizon, 0.0, 0.0]))
    _WARM.add(key)


def run_episode(task: EpisodeTask) -> Episode:
    """Fly one task's episode and attribute its contact or near miss (shard function)."""
    import time

    import torch

    from e2eplan.sim.loop import fly, fly_settings

    torch.set_num_threads(1)
    world = _worlds(task.worlds, os.stat(task.worlds).st_mtime_ns)[task.world]
    params = params_at_speed(task.params, task.speed_limit)
    planner = make_planner(task)
    warm_up(planner, world, params, (task.planner, task.model))
    t0 = time.perf_counter()
    rollout = fly(world, planner, task.seed, fly_settings(params), world_name=task.world)
    calls = planner.calls.arrays(planner.n_points) if hasattr(planner, "calls") else {}
    b = params.bench
    near = params.common.drone_radius if b.near_miss < 0 else b.near_miss
    event, t_event, cause = attribute(world, rollout, calls, margin=params.common.drone_radius, near_miss=near,
                                      replan_period_ms=1e3 / params.sim.replan_rate, leave_tol=b.leave_tol)
    return Episode(rollout=rollout, speed_limit=task.speed_limit, sweep=task.sweep, calls=calls, event=event,
                   event_time=t_event, cause=cause, wall_s=time.perf_counter() - t0)


def cube_excess(points_plan: np.ndarray, centers: np.ndarray, half: np.ndarray) -> np.ndarray:
    """(..., Nλ) ∞-norm distance (m) by which each point (..., Nλ, 3) lies outside its own cube
    (centres (..., Nλ, 3), half sides (..., Nλ)); ≤ 0 inside."""
    return np.max(np.abs(np.asarray(points_plan) - np.asarray(centers)), axis=-1) - np.asarray(half)


def attribute(world: World, r: Rollout, calls: dict[str, np.ndarray], *, margin: float, near_miss: float,
              replan_period_ms: float, leave_tol: float) -> tuple[str, float, str]:
    """(event, time, cause) of an episode (see the module docstring); ('', nan, '') without event."""
    if r.position.shape[0] == 0:
        return ("contact", 0.0, "late") if r.collided else ("", float("nan"), "")
    if r.collided:
        event, k = "contact", r.position.shape[0] - 1
    elif r.min_clearance < near_miss:
        event = "near_miss"
        k = int(np.argmin(signed_distance(world, r.position, bounds=True)))
    else:
        return "", float("nan"), ""
    t = float(r.time[k])
    rows = np.flatnonzero(r.plan_time <= t + 1e-9)
    if rows.size == 0:
        return event, t, "late"
    j = int(rows[-1])
    if r.plan_action[j] != "new" or r.plan_latency_ms[j] > replan_period_ms:
        return event, t, "late"
    ref = r.reference[k]
    if float(signed_distance(world, ref[None], bounds=True)[0]) >= margin:
        return event, t, "tracking"
    if not calls:
        return event, t, "unsafe_plan"
    p_plan = world_to_planning(ref[None], calls["frame_position"][j], calls["frame_yaw"][j])[0]
    excess = np.max(np.abs(p_plan[None] - calls["cube_center"][j]), axis=-1) - calls["cube_half"][j]
    return event, t, "left_cubes" if float(excess.min()) > leave_tol else "unsafe_cubes"
