"""The worlds artifact (schema ``e2eplan/worlds``, DESIGN §3): schema, writer helpers, reader."""

from __future__ import annotations

import os
from dataclasses import dataclass

import h5py
import numpy as np

from e2eplan.artifacts import Schema, open_artifact, register_schema
from e2eplan.errors import ArtifactError
from e2eplan.geometry import World

SPLITS = ("train", "val", "test")
"""Split names; their index is the split code other artifacts store (0 train, 1 val, 2 test)."""


def _validate(f: h5py.File) -> list[str]:
    problems: list[str] = []
    if "worlds" not in f:
        return ["missing group /worlds"]
    for name, g in f["worlds"].items():
        for key, width in (("columns", 4), ("rings", 6)):
            if key not in g:
                problems.append(f"/worlds/{name}: missing {key}")
            elif g[key].ndim != 2 or g[key].shape[1] != width:
                problems.append(f"/worlds/{name}/{key}: shape {g[key].shape}, expected (n, {width})")
            elif not np.all(np.isfinite(g[key][()])):
                problems.append(f"/worlds/{name}/{key}: non-finite values")
        for attr in ("size", "seed", "split"):
            if attr not in g.attrs:
                problems.append(f"/worlds/{name}: missing attribute {attr}")
        split = g.attrs.get("split")
        if split is not None and str(split) not in SPLITS:
            problems.append(f"/worlds/{name}: split {split!r} not one of {SPLITS}")
        if "columns" in g and g["columns"].ndim == 2 and g["columns"].shape[0] and np.any(g["columns"][:, 2] <= 0):
            problems.append(f"/worlds/{name}/columns: non-positive radius")
    return problems


def _summarize(f: h5py.File) -> dict:
    groups = f["worlds"]
    splits = {s: 0 for s in SPLITS}
    n_col, n_ring = [], []
    for g in groups.values():
        splits[str(g.attrs["split"])] += 1
        n_col.append(g["columns"].shape[0])
        n_ring.append(g["rings"].shape[0])
    first = next(iter(groups.values()), None)
    return {
        "worlds": len(groups),
        "splits": splits,
        "size": [float(v) for v in first.attrs["size"]] if first is not None else None,
        "columns_per_world": {"min": int(min(n_col, default=0)), "mean": float(np.mean(n_col)) if n_col else 0.0, "max": int(max(n_col, default=0))},
        "rings_per_world": {"min": int(min(n_ring, default=0)), "mean": float(np.mean(n_ring)) if n_ring else 0.0, "max": int(max(n_ring, default=0))},
    }


WORLDS_SCHEMA = register_schema(Schema(name="e2eplan/worlds", version=1, validate=_validate, summarize=_summarize))


@dataclass(frozen=True)
class WorldRecord:
    """One world of a worlds file with its metadata."""

    name: str
    index: int
    """Position in the sorted world names (what other artifacts store as ``world``)."""
    world: World
    split: str
    seed: int


def write_world(group: h5py.Group, name: str, world: World, *, seed: int, split: str) -> None:
    """Write one world under ``group/name`` as DESIGN §3."""
    from e2eplan.artifacts import write_dataset

    g = group.create_group(name)
    write_dataset(g, "columns", world.columns.astype(np.float64))
    write_dataset(g, "rings", world.rings.astype(np.float64))
    g.attrs["size"] = world.size.astype(np.float64)
    g.attrs["seed"] = np.int64(seed)
    g.attrs["split"] = split


def read_worlds(path: str | os.PathLike) -> list[WorldRecord]:
    """Every world of a worlds file, in sorted-name order (the index other artifacts use).

    The whole file is verified first (values and stored hashes): a changed file is refused by name."""
    with open_artifact(path, WORLDS_SCHEMA, verify=True) as f:
        if "worlds" not in f:
            raise ArtifactError(f"{path}: missing group /worlds")
        out = []
        for i, name in enumerate(sorted(f["worlds"].keys())):
            g = f["worlds"][name]
            for key in ("columns", "rings"):
                if key not in g:
                    raise ArtifactError(f"{path}: /worlds/{name} has no {key}")
                if not np.all(np.isfinite(g[key][()])):
                    raise ArtifactError(f"{path}: /worlds/{name}/{key} has non-finite values")
            out.append(
                WorldRecord(
                    name=name,
                    index=i,
                    world=World(columns=g["columns"][()], rings=g["rings"][()], size=g.attrs["size"]),
                    split=str(g.attrs["split"]),
                    seed=int(g.attrs["seed"]),
                )
            )
        return out


def content_hash(path: str | os.PathLike) -> str:
    with open_artifact(path, WORLDS_SCHEMA) as f:
        return str(f.attrs["content_sha256"])
