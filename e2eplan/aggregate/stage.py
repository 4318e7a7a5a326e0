"""Stage aggregate: ``main(params, worlds, model, primitives, out, round_=1)`` writes one DAgger
round's dataset (schema e2eplan/dataset, the same as render-dataset's).

1. Check, before any work: every chosen world is a train world (all train worlds by default;
   val and test worlds are refused by name), the model flies the library given (K, Nλ and its
   primitives, and it records this worlds file and this primitives file), and its mode fits
   ``aggregate.planner``.
2. Fly ``aggregate.episodes_per_world`` seeded closed-loop episodes of the learned planner in
   every chosen world and label the visited states by the expert (:mod:`e2eplan.aggregate.visit`);
   shards are runs of one world's episodes in a spawn pool (``run_shards``).
3. Write the labelled states as a dataset with render-dataset's own functions: the labels by
   :func:`~e2eplan.render.stage.sample_labels` (label primitive = the nearest primitive of the
   library in its normalised planning-frame features, as build-primitives assigns), the depth
   images by :func:`~e2eplan.render.stage.write_samples` (render_dataset's renderer at the state's
   position with the flatness attitude of its acceleration and the planning yaw — the attitude
   every dataset image has, so the train stage recovers the planning yaw from it). ``split`` is
   0 (train) everywhere and ``expert`` is -1 (:data:`~e2eplan.render.dataset_io.NO_EXPERT_ROW`).

Episode e of world w in round r flies sim seed SeedSequence([aggregate.seed, r, w, e]); with the
planner's latency deterministic (``aggregate.latency``: fixed or none), the file is byte-identical
for any worker count.
"""

from __future__ import annotations

import json
import os
from collections import Counter
from pathlib import Path
from typing import TYPE_CHECKING, Optional

import numpy as np

from e2eplan.aggregate.visit import Shard, ShardResult, fly_shard
from e2eplan.artifacts import require_built_from, require_same_library
from e2eplan.configlib import stage_config
from e2eplan.errors import ArtifactError, ConfigError
from e2eplan.expert.io import ExpertTable
from e2eplan.parallel import episode_runs, run_shards
from e2eplan.primitives.io import PRIMITIVES_SCHEMA, PrimitiveLibrary, read_primitives
from e2eplan.primitives.stage import PRIMITIVES
from e2eplan.registry import Input, Option, Output, Stage
from e2eplan.render.dataset_io import DATASET_SCHEMA, NO_EXPERT_ROW
from e2eplan.render.stage import sample_labels, write_samples
from e2eplan.world.io import WORLDS_SCHEMA, WorldRecord, read_worlds
from e2eplan.world.stage import WORLDS

if TYPE_CHECKING:  # the Params aggregate sits on top (it imports every stage's config)
    from e2eplan.config import Params

MODE_OF_PLANNER = {"learned": "joint", "learned-noopt": "imitation"}
"""The training mode of the model each ``aggregate.planner`` flies (DESIGN §9)."""


def episode_seed(seed: int, round_: int, world_index: int, episode: int) -> int:
    """The sim seed (31 bits) of episode ``episode`` of world ``world_index`` in round ``round_``."""
    return int(np.random.SeedSequence([int(seed), int(round_), int(world_index), int(episode)]).generate_state(1)[0] >> 1)


def choose_worlds(records: list[WorldRecord], names: list[str] | tuple[str, ...], path: str | os.PathLike) -> list[WorldRecord]:
    """The worlds to fly: the named ones (all must be train worlds), else every train world."""
    by_name = {r.name: r for r in records}
    if names:
        chosen = []
        for name in names:
            if name not in by_name:
                raise ConfigError(f"--world {name!r}: no such world in {path}")
            if by_name[name].split != "train":
                raise ConfigError(f"--world {name}: a {by_name[name].split} world of {path}; aggregate flies train worlds only "
                                  f"(nothing from val or test worlds may enter training)")
            chosen.append(by_name[name])
        return sorted(chosen, key=lambda r: r.index)
    chosen = [r for r in records if r.split == "train"]
    if not chosen:
        raise ArtifactError(f"{path}: no train worlds; aggregate flies train worlds only")
    return chosen


def check_model(params: Params, model: str | os.PathLike, lib: PrimitiveLibrary, worlds: str | os.PathLike) -> None:
    """Refuse a model that does not fly this library and these worlds (one line each)."""
    from e2eplan.train.checkpoint import load_trained
    from e2eplan.train.io import MODEL_SCHEMA

    net, mf, common = load_trained(model)
    require_same_library(model, "the model", net.primitives.numpy(), lib.path, lib.primitives)
    lib.require_compatible(pieces=common.pieces, lam=common.lam, horizon=common.horizon)
    require_built_from(model, MODEL_SCHEMA, "primitives", lib.path, PRIMITIVES_SCHEMA, "trained with", required=False)
    require_built_from(model, MODEL_SCHEMA, "worlds", worlds, WORLDS_SCHEMA, "trained on", required=False)
    want_mode = MODE_OF_PLANNER[params.aggregate.planner]
    if mf.mode != want_mode:
        raise ArtifactError(f"{model}: aggregate.planner {params.aggregate.planner!r} flies a {want_mode} model, this one was trained in {mf.mode} mode")


def make_shards(params: Params, chosen: list[WorldRecord], model: str | os.PathLike, round_: int, workers: int) -> list[Shard]:
    """Runs of consecutive episodes per world, about 4 shards per worker in all (the result does
    not depend on the split: every episode is flown and labelled on its own)."""
    cfg = params.aggregate
    E = cfg.episodes_per_world
    shards = []
    for rec in chosen:
        for run in episode_runs(E, len(chosen), workers):
            episodes = tuple(run)
            shards.append(Shard(params=params, model=str(model), world_index=rec.index, world_name=rec.name,
                                columns=rec.world.columns, rings=rec.world.rings, size=rec.world.size, episodes=episodes,
                                seeds=tuple(episode_seed(cfg.seed, round_, rec.index, e) for e in episodes)))
    return shards


def summarize(results: list[ShardResult]) -> dict:
    """The counts of a round (stored as the dataset's ``aggregate`` attribute, JSON)."""
    failures = Counter()
    for r in results:
        failures.update(r.failures)
    return {"episodes": int(sum(r.episodes for r in results)), "reached": int(sum(r.reached for r in results)),
            "collided": int(sum(r.collided for r in results)), "states": int(sum(r.states for r in results)),
            "considered": int(sum(r.considered for r in results)), "labelled": int(sum(len(r.table) for r in results)),
            "label_failures": {k: int(v) for k, v in sorted(failures.items())}}


def main(params: Params, worlds: str | os.PathLike, model: str | os.PathLike, primitives: str | os.PathLike,
         out: str | os.PathLike, *, round_: int = 1, world_names: list[str] | tuple[str, ...] = (), workers: int = 1,
         scheduler: str | None = None, quiet: bool = False) -> Path:
    """Fly, label and render one DAgger round; write the dataset to ``out``."""
    cfg = params.aggregate
    if not 1 <= round_ <= max(cfg.rounds, 1):
        raise ConfigError(f"--round {round_}: aggregate.rounds = {cfg.rounds}; rounds are numbered 1..{max(cfg.rounds, 1)}")
    records = read_worlds(worlds)
    chosen = choose_worlds(records, tuple(world_names), worlds)
    lib = read_primitives(primitives)
    check_model(params, model, lib, worlds)
    shards = make_shards(params, chosen, model, round_, workers)
    results = run_shards(fly_shard, shards, workers=workers, scheduler=scheduler, description=f"aggregate round {round_}",
                         unit="states", count=lambda r: len(r.table), quiet=quiet)
    c = params.common
    tables = [r.table for r in results if len(r.table)]
    table = ExpertTable.concat(tables) if tables else ExpertTable.empty(c.pieces, c.lam)
    labels = lib.label(lib.features(table.points, table.start_state[:, 0], table.start_yaw))
    data = sample_labels(table, labels)
    data["expert"] = np.full(len(table), NO_EXPERT_ROW, np.int64)
    summary = summarize(results)
    if not quiet:
        import sys

        print(f"aggregate round {round_}: {summary['episodes']} episodes in {len(chosen)} train worlds "
              f"({summary['reached']} reached, {summary['collided']} collided), {summary['labelled']} of "
              f"{summary['considered']} states labelled", file=sys.stderr)
    config = {**stage_config(params, "common", "record_experts", "render_dataset", "sim", "bench", "aggregate"),
              "round": int(round_), "worlds": [r.name for r in chosen]}
    return write_samples(params, out, data, worlds, k=lib.k, inputs={"worlds": worlds, "model": model, "primitives": primitives},
                         config=config, workers=workers, scheduler=scheduler, quiet=quiet, description=f"aggregate render {round_}",
                         attrs={"source": "aggregate", "round": np.int64(round_), "aggregate": json.dumps(summary, sort_keys=True)})


def _run(params: Params, v: dict) -> Path:
    return main(params, v["worlds"], v["model"], v["primitives"], v["out"], round_=v["round_"], world_names=tuple(v["world"] or ()),
                workers=v["workers"], scheduler=v["scheduler"], quiet=v["quiet"])


MODEL = Input("--model", "e2eplan/model", "The model to fly (schema e2eplan/model; a joint model for aggregate.planner 'learned').",
              "model.h5")
"""The model the round flies."""

STAGE = Stage(
    name="aggregate",
    help="One DAgger round: fly the learned model on the train worlds, label each replanning state by the expert, render it.",
    inputs=(WORLDS, MODEL, PRIMITIVES),
    output=Output(DATASET_SCHEMA.name, "dataset-agg-1.h5", "Output dataset of the round (schema e2eplan/dataset, all train)."),
    sections=("common", "record_experts", "render_dataset", "sim", "bench", "aggregate"),
    main=main,
    options=(Option("--round", int, 1, "DAgger round (1..aggregate.rounds): seeds the round's episodes.", name="round_",
                    limits={"min": 1}),
             Option("--world", Optional[list[str]], None,
                    "Fly only this train world (repeatable; default: every train world). Val and test worlds are refused.")),
    sharded=True,
    run=_run,
)
