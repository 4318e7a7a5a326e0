"""Stage gen-worlds: ``main(params, out, workers)`` writes worlds.h5 (schema e2eplan/worlds)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from e2eplan.artifacts import write_artifact
from e2eplan.configlib import stage_config
from e2eplan.errors import ConfigError
from e2eplan.parallel import run_shards
from e2eplan.registry import Input, Output, Picture, Stage
from e2eplan.world.config import GenWorldsConfig
from e2eplan.world.generate import assign_splits, generate_world, world_names
from e2eplan.world.io import WORLDS_SCHEMA, read_worlds, write_world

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


def world_index(file: str | os.PathLike, names: list[str], world: str | None) -> int | None:
    """``--world`` as an index into the sorted world names of ``file``: a number or a name (None:
    not given); ConfigError (exit 2) naming the range or the first few names."""
    if world is None:
        return None
    if world.strip().lstrip("-").isdigit():
        i = int(world)
        if not 0 <= i < len(names):
            raise ConfigError(f"--world {world}: {file} has worlds 0..{len(names) - 1}")
        return i
    if world not in names:
        shown = ", ".join(names[:4]) + (", ..." if len(names) > 4 else "")
        raise ConfigError(f"--world {world!r}: no such world in {file} (names: {shown}; or give an index)")
    return names.index(world)


def world_name(worlds: str | os.PathLike, world: str) -> str:
    """``--world`` of a worlds file as a world name (a name, or an index like ``inspect --world``)."""
    names = [r.name for r in read_worlds(worlds)]
    return names[world_index(worlds, names, world)]


def picture(file: Path, info: dict, world: str | None = None):
    """The top view of one world of a worlds file (``world``: index or name; default the first)."""
    from e2eplan.world.plot import save_world_png

    records = read_worlds(file)
    rec = records[world_index(file, [r.name for r in records], world) or 0]
    return lambda png: save_world_png(rec.world, png, title=f"{rec.name} ({rec.split})")


WORLDS = Input("--worlds", WORLDS_SCHEMA.name, "Worlds artifact from gen-worlds (schema e2eplan/worlds).", "worlds.h5")
"""The worlds input every later stage takes."""

STAGE = Stage(
    name="gen-worlds",
    help="Generate seeded random worlds of columns and rings, split into train/val/test.",
    inputs=(),
    output=Output(WORLDS_SCHEMA.name, "worlds.h5", "Output worlds artifact (HDF5, schema e2eplan/worlds)."),
    sections=("gen_worlds",),
    main=main,
    picture=Picture(picture, help="Also write a top-down PNG preview of the first world.", options=("world",)),
    sharded=True,
)
