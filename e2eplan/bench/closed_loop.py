"""The closed loop (paper Table 2): seeded episodes of every planner on the test worlds.

Episodes are the same for every planner: :func:`e2eplan.sim.loop.fly` draws the start, the goal
and the camera noise from (``sim.seed``, episode seed) alone. One shard is one episode
(:func:`run_episode_task`, a module-level function run by :func:`e2eplan.parallel.run_shards`), and it
depends on its task only, so the rollouts do not depend on ``--workers`` or ``--scheduler`` (with
``bench.latency = fixed``; their wall-clock latencies aside). Each worker runs torch on one thread.

Every task carries its objective and its latency: the speed limit, the time weight ρ (``common.rho``
for the main episodes, the sweep point's for the sweep, :func:`e2eplan.bench.config.sweep_rho_at`)
and ``sim.latency`` / ``sim.latency_ms`` (the planner's calibrated figure). Both planners of a
sweep point fly the same objective. Each episode's contact or near miss, and its timeout or stall,
is attributed (:mod:`e2eplan.bench.attribution`).
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from e2eplan.bench.attribution import attribute, attribute_end
from e2eplan.bench.config import sweep_rho_at
from e2eplan.bench.io import Episode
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
    rho: float | None = None
    """Time weight ρ of the objective (None: ``common.rho``)."""
    latency: str = "none"
    """``sim.latency`` of the episode."""
    latency_ms: float = 0.0
    """``sim.latency_ms`` of the episode (the planner's fixed figure)."""


def episode_tasks(params, worlds: str, test_worlds: list[str], models: dict[str, str],
                  latency_ms: dict[str, float] | None = None) -> list[EpisodeTask]:
    """Main episodes (every planner × test world × seed at ``common.limits.v_max`` and ``common.rho``),
    then the sweep's (sweep planners × speed limits × world × the first seeds, each point at its ρ),
    except the sweep point that is the main episodes' (same limit and ρ, enough seeds).
    ``latency_ms``: planner → fixed latency (ms) of ``bench.latency = fixed``."""
    b = params.bench
    v0, rho0 = float(params.common.limits.v_max), float(params.common.rho)
    lat = dict(latency_ms or {})

    def task(w, p, s, v, sweep, rho):
        return EpisodeTask(str(worlds), w, p, models.get(p), s, float(v), sweep, params, float(rho), b.latency,
                           float(lat.get(p, 0.0)))

    tasks = [task(w, p, s, v0, False, rho0) for p in b.planners for w in test_worlds for s in range(b.episodes_per_world)]
    for p in b.sweep_planners:
        for v in b.speed_limits:
            rho = sweep_rho_at(b, v, rho0, v0)
            if (np.isclose(v, v0) and np.isclose(rho, rho0) and p in b.planners
                    and b.sweep_episodes_per_world <= b.episodes_per_world):
                continue  # the main episodes serve
            tasks += [task(w, p, s, v, True, rho) for w in test_worlds for s in range(b.sweep_episodes_per_world)]
    return tasks


@lru_cache(maxsize=4)
def _worlds(path: str, mtime_ns: int) -> dict[str, World]:
    from e2eplan.world.io import read_worlds

    return {r.name: r.world for r in read_worlds(path)}


def world_of(path: str, name: str) -> World:
    """A world of a worlds file by name (the file read once per process and modification time)."""
    return _worlds(path, os.stat(path).st_mtime_ns)[name]


def params_at_speed(params, v_max: float, *, rho: float | None = None, latency: str | None = None,
                    latency_ms: float | None = None):
    """``params`` with the speed limit replaced, ``common.rho`` replaced by ``rho`` (when given),
    ``sim.latency`` / ``sim.latency_ms`` set (when given) and ``bench.time_limit`` applied to the sim."""
    c = params.common
    common = dataclasses.replace(c, limits=dataclasses.replace(c.limits, v_max=float(v_max)),
                                 rho=float(c.rho if rho is None else rho))
    sim = params.sim if params.bench.time_limit <= 0 else dataclasses.replace(params.sim, time_limit=params.bench.time_limit)
    if latency is not None:
        sim = dataclasses.replace(sim, latency=latency)
    if latency_ms is not None:
        sim = dataclasses.replace(sim, latency_ms=float(latency_ms))
    return dataclasses.replace(params, common=common, sim=sim)


def task_params(task: EpisodeTask):
    """The resolved params of a task: its speed limit, ρ and latency."""
    return params_at_speed(task.params, task.speed_limit, rho=task.rho, latency=task.latency, latency_ms=task.latency_ms)


def planner_for_task(task: EpisodeTask):
    """The planner of a task at its speed limit and ρ."""
    from e2eplan.sim.stage import planner_from_params

    p = task_params(task)
    kind = PlannerKind(task.planner)
    if kind is PlannerKind.CLASSICAL:
        return planner_from_params(kind, p)
    from e2eplan.sim.planners.learned import learned_planner

    return learned_planner(kind, p.common, p.bench, task.model, v_max=task.speed_limit, rho=p.common.rho)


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


def speed_summary(world: World, r: Rollout, *, open_clearance: float, edge: float) -> tuple[float, float]:
    """(max speed, mean speed on open stretches) of a rollout, m/s. Open: logged samples whose clearance
    to the obstacles (ground and ceiling excluded) exceeds ``open_clearance`` and that are farther
    than ``edge`` from the start and from the goal (the speed-up and the arrival are not cruise);
    NaN when there are none."""
    if r.position.shape[0] == 0:
        return float("nan"), float("nan")
    speed = np.linalg.norm(r.velocity, axis=1)
    clear = signed_distance(world, r.position, bounds=False)
    far = (np.linalg.norm(r.position - np.asarray(r.start)[None], axis=1) > edge) & \
          (np.linalg.norm(r.position - np.asarray(r.goal)[None], axis=1) > edge)
    sel = (clear > open_clearance) & far
    return float(speed.max()), float(speed[sel].mean()) if sel.any() else float("nan")


def run_episode_task(task: EpisodeTask) -> Episode:
    """Fly one task's episode and attribute its contact or near miss and its timeout (shard function)."""
    import time

    import torch

    from e2eplan.sim.loop import fly, fly_settings

    torch.set_num_threads(1)
    world = world_of(task.worlds, task.world)
    params = task_params(task)
    planner = planner_for_task(task)
    warm_up(planner, world, params, (task.planner, task.model))
    t0 = time.perf_counter()
    rollout = fly(world, planner, task.seed, fly_settings(params), world_name=task.world)
    calls = planner.calls.arrays(planner.n_points) if hasattr(planner, "calls") else {}
    b = params.bench
    near = params.common.drone_radius if b.near_miss < 0 else b.near_miss
    event, t_event, cause = attribute(world, rollout, calls, margin=params.common.drone_radius, near_miss=near,
                                      replan_period_ms=1e3 / params.sim.replan_rate, leave_tol=b.leave_tol,
                                      latency=task.latency, fixed_ms=task.latency_ms)
    end_cause = attribute_end(rollout, window=params.sim.stall_time, near=params.common.horizon)
    v_top, v_open = speed_summary(world, rollout, open_clearance=b.open_clearance, edge=0.5 * params.common.horizon)
    return Episode(rollout=rollout, speed_limit=task.speed_limit, sweep=task.sweep, calls=calls, event=event,
                   event_time=t_event, cause=cause, wall_s=time.perf_counter() - t0, end_cause=end_cause,
                   rho=float(params.common.rho), latency=task.latency, latency_fixed_ms=float(task.latency_ms),
                   max_speed=v_top, open_speed=v_open)

