"""Calibrations on this machine, never on the test episodes: each planner's fixed latency, and the
speed sweep's time weights.

**Latency** (:func:`calibrate_latency`, run by the bench before its closed loop when
``bench.latency = fixed`` and ``bench.latency_ms`` is empty). The fixed figure of a planner is the
p50 of ``bench.latency_calls`` plan calls, each timed as the loop times it (the planner's
``latency_ms['total']``: depth in → trajectory out), in the bench's process on one torch thread,
after two untimed warm-up calls:

- learned planners: their sim planner (the same object and ρ the episodes fly, at
  ``common.limits.v_max``) on test-split images of the dataset — depth, velocity, acceleration and
  local goal of each row, at the row's camera pose (rows evenly spaced over the split, cycled when
  there are fewer). Their cost hardly depends on the scene: one network pass and k optimisations;
- the classical planner: calibration flights on the **val** worlds (train worlds when there are
  none) with ``sim.latency = measured``, seeds 0, 1, … until that many calls. Its cost depends on
  the map it has built and the search it needs, which only a flight produces; replaying
  unrelated test images into an empty map would time a smaller map and an easier search.

The figure is recorded in rollouts.h5 (``latency_calibration``) and metrics.json.

**Sweep** (:func:`sweep_calibration`, ``benchmarks/calibrate_sweep.py``): the classical planner
flown on the val worlds at each speed limit for a few candidate ρ; per (speed, ρ) the success
and the mean, open-stretch and largest speeds, to choose ``bench.sweep_rho``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from e2eplan.bench.closed_loop import EpisodeTask, planner_for_task, run_episode_task
from e2eplan.sim.planners.base import PlannerKind

WARM_CALLS = 2
"""Untimed calls before the timed ones."""


def _summary(ms: np.ndarray, source: str) -> dict:
    ms = np.asarray(ms, dtype=np.float64)
    return {"latency_fixed_ms": float(np.percentile(ms, 50)), "mean_ms": float(ms.mean()),
            "p95_ms": float(np.percentile(ms, 95)), "calls": int(ms.size), "source": source}


def calibration_worlds(worlds: str | os.PathLike) -> list[str]:
    """The worlds calibrations fly: the val split, else the train split (never test)."""
    from e2eplan.errors import ArtifactError
    from e2eplan.world.io import read_worlds

    records = read_worlds(worlds)
    for split in ("val", "train"):
        names = [r.name for r in records if r.split == split]
        if names:
            return names
    raise ArtifactError(f"{worlds}: no val or train worlds to calibrate on (calibration never flies test worlds)")


def latency_on_images(planner, data, n_calls: int) -> np.ndarray:
    """(n_calls,) total latency (ms) of a sim planner's calls on the rows of ``data`` (a DepthDataset
    with images: test-split rows), each at its row's planning frame and camera pose, cycling the
    rows; after :data:`WARM_CALLS` untimed calls."""
    from e2eplan.frames import planning_to_world, vectors_planning_to_world
    from e2eplan.sim.planners.base import VehicleState
    from e2eplan.train.data import planning_yaw

    S = int(data.velocity.shape[0])
    if S == 0:
        raise ValueError("no rows to time the planner on")
    yaw = planning_yaw(data.quaternion)
    out = np.empty(n_calls)
    for i in range(-WARM_CALLS, n_calls):
        s = i % S
        p = data.position[s].astype(np.float64)
        v = vectors_planning_to_world(data.velocity[s][None].astype(np.float64), yaw[s])[0]
        a = vectors_planning_to_world(data.acceleration[s][None].astype(np.float64), yaw[s])[0]
        goal = planning_to_world(data.goal[s][None].astype(np.float64), p, yaw[s])[0]
        state = VehicleState(time=0.0, position=p, velocity=v, acceleration=a,
                             quaternion=data.quaternion[s].astype(np.float64), yaw=float(yaw[s]))
        res = planner.plan(data.depth_m(s), state, goal)
        if i >= 0:
            out[i] = float(res.latency_ms["total"])
    return out


def latency_by_flight(params, worlds: str, names: list[str], n_calls: int, max_episodes: int = 64) -> tuple[np.ndarray, list[str]]:
    """(≥ n_calls,) total latency (ms) of the classical planner's calls along flights with
    ``sim.latency = measured`` on ``names`` (seeds 0, 1, … round robin; each flight at most as long
    as n_calls replans need), and the flights flown."""
    import dataclasses

    v0 = float(params.common.limits.v_max)
    limit = params.bench.time_limit if params.bench.time_limit > 0 else params.sim.time_limit
    enough = n_calls / params.sim.replan_rate + 2.0  # s of flight that make n_calls calls (ticks while one is pending skip)
    params = dataclasses.replace(params, bench=dataclasses.replace(params.bench, time_limit=float(min(limit, enough))))
    ms: list[np.ndarray] = []
    flown: list[str] = []
    for e in range(max_episodes):
        w, seed = names[e % len(names)], e // len(names)
        task = EpisodeTask(os.fspath(worlds), w, PlannerKind.CLASSICAL.value, None, seed, v0, False, params,
                           float(params.common.rho), "measured", float(params.sim.latency_ms))
        ep = run_episode_task(task)
        ms.append(np.asarray(ep.rollout.plan_latency_ms, dtype=np.float64))
        flown.append(f"{w}#{seed}")
        if sum(m.size for m in ms) >= n_calls:
            break
    return (np.concatenate(ms) if ms else np.zeros(0)), flown


def calibrate_latency(params, worlds, dataset, test_rows: np.ndarray, models: dict[str, str]) -> dict[str, dict]:
    """planner → {latency_fixed_ms (the p50), mean_ms, p95_ms, calls, source} for every planner of
    ``bench.planners`` (see the module docstring); ``bench.latency_ms`` when given (source 'config')."""
    import torch

    from e2eplan.render.dataset_io import read_dataset

    b = params.bench
    if b.latency_ms:
        return {p: {"latency_fixed_ms": float(x), "source": "config (bench.latency_ms)"} for p, x in zip(b.planners, b.latency_ms)}
    torch.set_num_threads(1)
    n = int(b.latency_calls)
    out: dict[str, dict] = {}
    data = None
    for p in b.planners:
        if PlannerKind(p) is PlannerKind.CLASSICAL:
            names = calibration_worlds(worlds)
            ms, flown = latency_by_flight(params, os.fspath(worlds), names, n)
            if not ms.size:
                raise ValueError("the classical calibration flights made no plan call")
            out[p] = _summary(ms[:max(n, 1)], f"classical flights on {', '.join(flown)} (sim.latency=measured)")
            continue
        if data is None:
            rows = np.asarray(test_rows)
            if rows.size > n:
                rows = rows[np.unique(np.linspace(0, rows.size - 1, n).round().astype(np.int64))]
            data = read_dataset(dataset, rows=rows)
        task = EpisodeTask(os.fspath(worlds), "", p, models.get(p), 0, float(params.common.limits.v_max), False, params,
                           float(params.common.rho), "none", 0.0)
        planner = planner_for_task(task)
        out[p] = _summary(latency_on_images(planner, data, n), f"{data.velocity.shape[0]} test-split images")
    return out


# ------------------------------------------------------------------------------------ sweep


@dataclass(frozen=True)
class SweepCell:
    """One (speed limit, ρ) of the sweep calibration, over its val episodes."""

    speed_limit: float
    rho: float
    episodes: int
    reached: int
    mean_speed: float
    """Mean over episodes of path length / flight time (m/s)."""
    open_speed: float
    """Mean over episodes of the mean speed on open stretches (m/s; NaN when none had any)."""
    open_median: float
    """Median over episodes of the same."""
    max_speed: float
    """Largest logged speed of any episode (m/s)."""

    @property
    def open_ratio(self) -> float:
        return self.open_speed / self.speed_limit


def sweep_calibration(params, worlds: str | os.PathLike, names: list[str], cells: list[tuple[float, float]], seeds: int,
                      *, workers: int = 1, quiet: bool = True) -> list[SweepCell]:
    """Fly the classical planner on worlds ``names`` (val) for every (speed limit, ρ) of ``cells``,
    ``seeds`` episodes per world, with the bench's latency mode ('fixed' uses ``sim.latency_ms``)."""
    from e2eplan.parallel import run_shards

    b = params.bench
    latency = b.latency
    fixed = float(params.sim.latency_ms)
    tasks = [EpisodeTask(os.fspath(worlds), w, PlannerKind.CLASSICAL.value, None, s, float(v), True, params, float(r),
                         latency, fixed) for v, r in cells for w in names for s in range(seeds)]
    eps = run_shards(run_episode_task, tasks, workers=workers, description="calibration episodes", unit="episodes", quiet=quiet)
    out = []
    for v, r in cells:
        sel = [e for t, e in zip(tasks, eps) if t.speed_limit == float(v) and t.rho == float(r)]
        open_v = np.array([e.open_speed for e in sel if np.isfinite(e.open_speed)])
        out.append(SweepCell(float(v), float(r), len(sel), sum(e.rollout.reached for e in sel),
                             float(np.mean([e.rollout.mean_speed for e in sel])),
                             float(open_v.mean()) if open_v.size else float("nan"),
                             float(np.median(open_v)) if open_v.size else float("nan"),
                             float(max(e.max_speed for e in sel))))
    return out

