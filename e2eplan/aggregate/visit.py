"""The worker of aggregate: fly the learned planner, record the states it planned from, label them.

Order of calls: :func:`fly_shard` (one world's run of episodes) → for each episode
:func:`e2eplan.sim.loop.fly` with the planner wrapped in :class:`StateRecorder` → every
``replan_stride``-th recorded :class:`~e2eplan.sim.planners.base.VehicleState` is labelled by one
expert step (:func:`e2eplan.expert.planner.plan_step`, full knowledge of the world: the exact
geometry and the expert's occupancy grid) from its head (p, v, a) towards the local goal at the
horizon (the rule every planner uses, :func:`e2eplan.sim.planners.base.local_goal`), in the
planning frame of the call (``state.position``, ``state.yaw``). Failed labels are counted by reason.
"""

from __future__ import annotations

import dataclasses
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from e2eplan.expert.io import SPLIT_CODES, ExpertTable


class StateRecorder:
    """A loop planner that hands every call to ``inner`` and keeps the state of each ``plan`` call
    (world frame, as the loop gave it). Everything else (name, parts, reset, observe, the safety
    queries) is the inner planner's."""

    def __init__(self, inner) -> None:
        self.inner = inner
        self.states: list = []

    def __getattr__(self, name: str):
        return getattr(self.inner, name)

    def reset(self, world_size: np.ndarray) -> None:
        self.states = []
        self.inner.reset(world_size)

    def plan(self, depth: np.ndarray, state, goal: np.ndarray):
        self.states.append(state)
        return self.inner.plan(depth, state, goal)


@dataclass(frozen=True)
class Shard:
    """A run of episodes of one train world (everything a worker needs; picklable)."""

    params: object
    """The resolved :class:`e2eplan.config.Params`."""
    model: str
    """Model file the learned planner flies."""
    world_index: int
    """Index in the worlds file's sorted names."""
    world_name: str
    columns: np.ndarray
    rings: np.ndarray
    size: np.ndarray
    episodes: tuple[int, ...]
    """Episode numbers within the world."""
    seeds: tuple[int, ...]
    """The sim seed of each episode."""


@dataclass
class ShardResult:
    """Labelled states and counts of one shard."""

    table: ExpertTable
    """One row per labelled state (split train; step = the plan call's index in its episode)."""
    states: int = 0
    """States recorded at plan calls."""
    considered: int = 0
    """States the stride kept (labelled or failed)."""
    failures: dict = field(default_factory=dict)
    """Failed labels by reason."""
    episodes: int = 0
    reached: int = 0
    collided: int = 0


def fly_settings_for(params):
    """The episode settings of aggregate: the ``sim`` section with ``aggregate.time_limit`` and the
    deterministic latency ``aggregate.latency`` / ``latency_ms`` (a round must not depend on the
    machine's speed)."""
    from e2eplan.sim.loop import fly_settings

    cfg = params.aggregate
    settings = fly_settings(params)
    sim = settings.sim
    changes = {}
    if cfg.time_limit > 0:
        changes["time_limit"] = float(cfg.time_limit)
    if hasattr(sim, "latency"):  # the loop with latency (issue 19 part 1)
        changes.update(latency=cfg.latency, latency_ms=float(cfg.latency_ms))
    return dataclasses.replace(settings, sim=dataclasses.replace(sim, **changes)) if changes else settings


def _rows(steps: list, yaws: list[float], calls: list[int], world_index: int, episode: int) -> ExpertTable:
    m = len(steps)
    return ExpertTable(
        coeffs=np.stack([s.coeffs for s in steps]), durations=np.stack([s.durations for s in steps]),
        start_state=np.stack([s.head for s in steps]), start_yaw=np.asarray(yaws, dtype=np.float64),
        goal=np.stack([s.goal for s in steps]), world=np.full(m, world_index, np.int32),
        split=np.full(m, SPLIT_CODES["train"], np.int8), episode=np.full(m, episode, np.int32),
        step=np.asarray(calls, dtype=np.int32), points=np.stack([s.points for s in steps]),
        box_center=np.stack([s.box_center for s in steps]), box_half=np.stack([s.box_half for s in steps]),
        energy=np.array([s.energy for s in steps]), cost=np.array([s.cost for s in steps]),
    )


def fly_shard(shard: Shard) -> ShardResult:
    """Fly and label the shard's episodes; deterministic in the shard's content."""
    from e2eplan.expert.grid import build_grid
    from e2eplan.expert.planner import plan_step
    from e2eplan.expert.stage import settings_of
    from e2eplan.geometry import World
    from e2eplan.sim.loop import fly
    from e2eplan.sim.planners.base import local_goal
    from e2eplan.sim.planners.learned import learned_planner

    params = shard.params
    cfg, rx, st = params.aggregate, params.record_experts, settings_of(params)
    world = World(shard.columns, shard.rings, shard.size)
    grid = build_grid(world, rx.resolution, st.drone_radius, rx.grid_margin)
    settings = fly_settings_for(params)
    planner = StateRecorder(learned_planner(cfg.planner, params.common, params.bench, shard.model))
    tables, failures = [], Counter()
    out = ShardResult(table=ExpertTable.empty(st.pieces, st.lam))
    for e, seed in zip(shard.episodes, shard.seeds):
        rollout = fly(world, planner, seed, settings, world_name=shard.world_name)
        out.episodes += 1
        out.reached += int(rollout.reached)
        out.collided += int(rollout.collided)
        out.states += len(planner.states)
        steps, yaws, calls = [], [], []
        for call in range(0, len(planner.states), cfg.replan_stride):
            state = planner.states[call]
            out.considered += 1
            target, _ = local_goal(state.position, rollout.goal, st.horizon)
            result = plan_step(world, grid, rx, st, np.asarray(state.head, dtype=np.float64), target)
            if result.step is None:
                failures[result.reason] += 1
                continue
            steps.append(result.step)
            yaws.append(float(state.yaw))
            calls.append(call)
        if steps:
            tables.append(_rows(steps, yaws, calls, shard.world_index, shard.world_index * cfg.episodes_per_world + e))
    if tables:
        out.table = ExpertTable.concat(tables)
    out.failures = dict(failures)
    return out
