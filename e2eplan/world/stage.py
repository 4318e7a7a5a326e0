"""Stage gen-worlds: ``main(params, out, workers)`` writes worlds.h5 (schema e2eplan/worlds)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from e2eplan.artifacts import write_artifact
from e2eplan.configlib import stage_config
from e2eplan.parallel import run_shards
from e2eplan.world.config import GenWorldsConfig
from e2eplan.world.generate import assign_splits, generate_world, world_names
from e2eplan.world.io import WORLDS_SCHEMA, write_world

if TYPE_CHECKING:  # the Params aggregate sits on top (it imports every stage's config)
    from e2eplan.config import Params


def _generate_shard(args: tuple[GenWorldsConfig, list[int]]) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    cfg, indices = args
    out = []
    for i in indices:
        w = generate_world(cfg, i)
        out.append((w.columns, w.rings, w.size))
    return out


def main(params: Params, out: str | os.PathLike, *, workers: int = 1, scheduler: str | None = None, quiet: bool = False) -> Path:
    """Generate ``params.gen_worlds.count`` worlds and write them to ``out``."""
    cfg = params.gen_worlds
    names = world_names(cfg.count)
    splits = assign_splits(cfg.count, cfg.val_fraction, cfg.test_fraction, cfg.seed)
    per_shard = max(1, cfg.count // (4 * workers))
    shards = [(cfg, list(range(s, min(s + per_shard, cfg.count)))) for s in range(0, cfg.count, per_shard)]
    results = run_shards(
        _generate_shard, shards, workers=workers, scheduler=scheduler, description="gen-worlds", unit="worlds", count=len, quiet=quiet
    )
    from e2eplan.geometry import World

    out = Path(out)
    with write_artifact(out, WORLDS_SCHEMA, config=stage_config(params, "gen_worlds")) as f:
        group = f.create_group("worlds")
        i = 0
        for shard in results:
            for columns, rings, size in shard:
                write_world(group, names[i], World(columns, rings, size), seed=cfg.seed, split=splits[i])
                i += 1
    return out
