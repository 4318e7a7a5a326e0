"""Stage record-experts: ``main(params, worlds, out, ...)`` writes experts.h5 (schema e2eplan/experts).

Work is sharded by (world, run of episodes); every episode draws from its own seed sequence
(seed, world, episode) and each shard rebuilds its world's grid, so the artifact is byte-identical
for any worker count, local pool or Dask cluster. Episodes are numbered globally as
world_index · episodes_per_world + episode. On train worlds each episode's rows are followed by
its perturbed starts' rows (``record_experts.perturbed_per_state``, :mod:`e2eplan.expert.perturb`).
"""

from __future__ import annotations

import os
from collections import Counter
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from e2eplan.configlib import stage_config
from e2eplan.expert.config import RecordExpertsConfig
from e2eplan.expert.grid import build_grid
from e2eplan.expert.io import EXPERTS_SCHEMA, SPLIT_CODES, ExpertTable, write_experts
from e2eplan.expert.perturb import PERTURBED_STEP, perturb_episode
from e2eplan.expert.planner import ExpertPlannerSettings, record_expert_episode
from e2eplan.geometry import World
from e2eplan.parallel import episode_runs, run_shards
from e2eplan.registry import Input, Output, Picture, Stage, recorded_input
from e2eplan.world.io import read_worlds
from e2eplan.world.stage import WORLDS, world_index

if TYPE_CHECKING:  # the Params aggregate sits on top (it imports every stage's config)
    from e2eplan.config import Params


@dataclass(frozen=True)
class Shard:
    """A run of episodes of one world (everything a worker needs; picklable)."""

    cfg: RecordExpertsConfig
    settings: ExpertPlannerSettings
    world_index: int
    split: int
    columns: np.ndarray
    rings: np.ndarray
    size: np.ndarray
    episodes: tuple[int, ...]
    """Episode numbers within the world."""


@dataclass
class ShardResult:
    """Rows and counts of one shard."""

    table: ExpertTable
    failures: dict[str, int]
    attempted: int
    episodes: int
    reached: int
    timings: dict[str, float] = field(default_factory=dict)
    """Seconds per phase (benchmark only; never written to the artifact)."""
    perturbed: dict = field(default_factory=lambda: {"attempted": 0, "recorded": 0, "failures": {}})
    """The perturbed starts' share of the counts: attempted, recorded, failures (reason → count)."""


def settings_of(params: Params) -> ExpertPlannerSettings:
    """The ``common`` values the expert needs."""
    c = params.common
    return ExpertPlannerSettings(pieces=c.pieces, lam=c.lam, limits=c.limits, rho=c.rho,
                           drone_radius=c.drone_radius, horizon=c.horizon)


def _rows(steps: list, start_yaw: list[float], step_index: list[int], shard: Shard, episode: int) -> ExpertTable:
    """Rows of one episode's verified steps (world frame)."""
    m = len(steps)
    return ExpertTable(
        coeffs=np.stack([s.coeffs for s in steps]),
        durations=np.stack([s.durations for s in steps]),
        start_state=np.stack([s.head for s in steps]),
        start_yaw=np.array(start_yaw, dtype=np.float64),
        goal=np.stack([s.goal for s in steps]),
        world=np.full(m, shard.world_index, np.int32),
        split=np.full(m, shard.split, np.int8),
        episode=np.full(m, episode, np.int32),
        step=np.array(step_index, dtype=np.int32),
        points=np.stack([s.points for s in steps]),
        box_center=np.stack([s.box_center for s in steps]),
        box_half=np.stack([s.box_half for s in steps]),
        energy=np.array([s.energy for s in steps]),
        cost=np.array([s.cost for s in steps]),
    )


def record_shard(shard: Shard) -> ShardResult:
    """Fly the shard's episodes; deterministic in the shard's content.

    Each episode's rows come in step order, followed (train worlds only) by the rows of its
    perturbed starts (:mod:`e2eplan.expert.perturb`, step = -1)."""
    import time

    cfg, st = shard.cfg, shard.settings
    world = World(shard.columns, shard.rings, shard.size)
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    grid = build_grid(world, cfg.resolution, st.drone_radius, cfg.grid_margin)
    timings["grid"] = time.perf_counter() - t0
    perturb = cfg.perturbed_per_state > 0 and shard.split == SPLIT_CODES["train"]
    tables, failures, perturbed = [], Counter(), {"attempted": 0, "recorded": 0, "failures": Counter()}
    attempted = reached = 0
    for e in shard.episodes:
        ep = record_expert_episode(world, grid, cfg, st, shard.world_index, e, timings)
        attempted += ep.attempted
        reached += int(ep.reached)
        failures.update(ep.failures)
        number = shard.world_index * cfg.episodes_per_world + e
        if ep.steps:
            tables.append(_rows(ep.steps, ep.start_yaw, ep.step_index, shard, number))
        if perturb and ep.steps:
            extra = perturb_episode(world, grid, cfg, st, ep, shard.world_index, number, timings)
            perturbed["attempted"] += extra.attempted
            perturbed["recorded"] += len(extra.steps)
            perturbed["failures"].update(extra.failures)
            if extra.steps:
                tables.append(_rows(extra.steps, extra.start_yaw, [PERTURBED_STEP] * len(extra.steps), shard, number))
    attempted += perturbed["attempted"]
    failures.update(perturbed["failures"])
    table = ExpertTable.concat(tables) if tables else ExpertTable.empty(st.pieces, st.lam)
    return ShardResult(table=table, failures=dict(failures), attempted=attempted,
                       episodes=len(shard.episodes), reached=reached, timings=timings,
                       perturbed={**perturbed, "failures": dict(perturbed["failures"])})


def _trajectories(result: ShardResult) -> int:
    return len(result.table)


def make_shards(params: Params, worlds_path: str | os.PathLike, workers: int) -> list[Shard]:
    """Shards of consecutive episodes per world: about 4 per worker in all (results do not
    depend on the split; fewer, longer shards rebuild fewer grids)."""
    records = read_worlds(worlds_path)
    cfg, st = params.record_experts, settings_of(params)
    E = cfg.episodes_per_world
    shards = []
    for rec in records:
        for run in episode_runs(E, len(records), workers):
            shards.append(Shard(cfg=cfg, settings=st, world_index=rec.index, split=SPLIT_CODES[rec.split],
                                columns=rec.world.columns, rings=rec.world.rings, size=rec.world.size,
                                episodes=tuple(run)))
    return shards


def record(params: Params, worlds: str | os.PathLike, *, workers: int = 1, scheduler: str | None = None,
           quiet: bool = False) -> list[ShardResult]:
    """Run every shard (in shard order) without writing anything: for the stage and the benchmark."""
    shards = make_shards(params, worlds, workers)
    return run_shards(record_shard, shards, workers=workers, scheduler=scheduler, description="record-experts",
                      unit="trajectories", count=_trajectories, quiet=quiet)


def summarize(results: list[ShardResult]) -> dict:
    """The /summary counts of a run."""
    failures, p_failures = Counter(), Counter()
    for r in results:
        failures.update(r.failures)
        p_failures.update(r.perturbed["failures"])
    perturbed = {"attempted": int(sum(r.perturbed["attempted"] for r in results)),
                 "recorded": int(sum(r.perturbed["recorded"] for r in results)),
                 "failures": {k: int(v) for k, v in sorted(p_failures.items())}}
    return {
        "perturbed": perturbed,
        "attempted": int(sum(r.attempted for r in results)),
        "recorded": int(sum(len(r.table) for r in results)),
        "failures": {k: int(v) for k, v in sorted(failures.items())},
        "episodes": int(sum(r.episodes for r in results)),
        "episodes_reached": int(sum(r.reached for r in results)),
    }


def main(params: Params, worlds: str | os.PathLike, out: str | os.PathLike, *, workers: int = 1,
         scheduler: str | None = None, quiet: bool = False) -> Path:
    """Record expert trajectories in every world of ``worlds`` and write them to ``out``."""
    results = record(params, worlds, workers=workers, scheduler=scheduler, quiet=quiet)
    st = settings_of(params)
    table = ExpertTable.concat([r.table for r in results]) if results else ExpertTable.empty(st.pieces, st.lam)
    attrs = {"pieces": st.pieces, "lam": st.lam, "limits": asdict(st.limits), "rho": st.rho,
             "drone_radius": st.drone_radius, "horizon": st.horizon,
             "resolution": params.record_experts.resolution,
             "replan_interval": params.record_experts.replan_interval}
    out = Path(out)
    write_experts(out, table, summary=summarize(results), attrs=attrs,
                  config=stage_config(params, "common", "record_experts"), inputs={"worlds": worlds})
    return out


def picture(file: Path, info: dict, world: str | None = None):
    """The trajectories of one world over its top view (``world``: index or name; default the one
    with most trajectories); reads the worlds file the experts were recorded in."""
    from e2eplan.expert.plot import save_experts_png

    worlds = recorded_input(file, info, "worlds")
    index = world_index(worlds, [r.name for r in read_worlds(worlds)], world)
    return lambda png: save_experts_png(file, worlds, png, world=index)


EXPERTS = Input("--experts", EXPERTS_SCHEMA.name, "Experts artifact from record-experts (schema e2eplan/experts).", "experts.h5")
"""The experts input of build-primitives and render-dataset."""

STAGE = Stage(
    name="record-experts",
    help="Fly the classical corridor planner (grid search, boxes, MINCO) receding-horizon and record verified trajectories.",
    inputs=(WORLDS,),
    output=Output(EXPERTS_SCHEMA.name, "experts.h5", "Output experts artifact (schema e2eplan/experts)."),
    sections=("common", "record_experts"),
    main=main,
    picture=Picture(picture, options=("world",)),
    sharded=True,
)
