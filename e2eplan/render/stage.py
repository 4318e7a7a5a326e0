"""Stage render-dataset: ``main(params, worlds, experts, primitives, out)`` writes dataset.h5.

One sample per expert trajectory (schema in :mod:`e2eplan.render.dataset_io`): the camera sits at
the start position with the flatness attitude of the start acceleration and yaw, the depth image
of that world is rendered (PyBullet TinyRenderer by default), and the network's inputs and labels
are moved into the start planning frame.

Work is sharded by world (and a world's rows split beyond ``shard_images``): each task opens the
worlds file itself, builds the scene once, renders its rows and returns uint16 images. Tasks run
in a spawn pool (``workers``) or on a Dask cluster (``scheduler``); the parent writes the images
in experts-row order, ``block_images`` at a time, so the file is the same for any worker count.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from e2eplan.artifacts import open_artifact, require_attr_match, require_built_from, write_artifact, write_dataset
from e2eplan.configlib import stage_config
from e2eplan.errors import ArtifactError, ConfigError
from e2eplan.expert.io import ExpertTable, read_experts
from e2eplan.expert.stage import EXPERTS
from e2eplan.frames import cube_half_in_planning, flatness_quaternion, vectors_world_to_planning, world_to_planning
from e2eplan.geometry import World
from e2eplan.parallel import run_shards
from e2eplan.primitives.io import PrimitiveLibrary, read_primitives
from e2eplan.primitives.stage import PRIMITIVES
from e2eplan.registry import Output, Picture, Stage, recorded_input
from e2eplan.render.camera import Camera, augment_depth
from e2eplan.render.config import RenderDatasetConfig
from e2eplan.render.dataset_io import DATASET_SCHEMA, DEPTH_SCALE, depth_to_mm
from e2eplan.world.io import WORLDS_SCHEMA
from e2eplan.world.stage import WORLDS

if TYPE_CHECKING:  # the Params aggregate sits on top (it imports every stage's config)
    from e2eplan.config import Params


# --------------------------------------------------------------------------- labels


def sample_labels(table: ExpertTable, assignment: np.ndarray) -> dict[str, np.ndarray]:
    """Every non-image dataset of the samples (one per expert row), shapes as DESIGN §6.

    The planning frame of row m has its origin at start_state[m, 0] and heading start_yaw[m]
    (:func:`e2eplan.frames.world_to_planning`, the transform build-primitives uses). The camera
    attitude is the flatness attitude of the start acceleration and yaw.
    """
    p0, v0, a0 = table.start_state[:, 0], table.start_state[:, 1], table.start_state[:, 2]
    yaw = table.start_yaw
    M = len(table)
    return {
        "velocity": vectors_world_to_planning(v0[:, None, :], yaw)[:, 0],
        "acceleration": vectors_world_to_planning(a0[:, None, :], yaw)[:, 0],
        "goal": world_to_planning(table.goal[:, None, :], p0, yaw)[:, 0],
        "position": p0.astype(np.float64),
        "quaternion": flatness_quaternion(a0, yaw),
        "world": table.world.astype(np.int32),
        "expert": np.arange(M, dtype=np.int64),
        "split": table.split.astype(np.int8),
        "label_primitive": np.asarray(assignment, dtype=np.int32),
        "label_points": world_to_planning(table.points, p0, yaw),
        "label_box_center": world_to_planning(table.box_center, p0, yaw),
        "label_box_half": cube_half_in_planning(table.box_half, yaw),
    }


# --------------------------------------------------------------------------- input checks


def check_render_inputs(
    params: Params,
    worlds: str | os.PathLike,
    experts: str | os.PathLike,
    primitives: str | os.PathLike,
    table: ExpertTable,
    expert_attrs: dict,
    lib: PrimitiveLibrary,
    n_worlds: int,
) -> None:
    """Refuse mismatched inputs by name, each with a one-line ArtifactError."""
    from e2eplan.expert.io import EXPERTS_SCHEMA
    from e2eplan.primitives.io import PRIMITIVES_SCHEMA

    require_built_from(experts, EXPERTS_SCHEMA, "worlds", worlds, WORLDS_SCHEMA, "recorded from")
    require_built_from(primitives, PRIMITIVES_SCHEMA, "experts", experts, EXPERTS_SCHEMA, "built from")
    common = params.common
    nl = common.pieces * common.lam
    require_attr_match(experts, "Nλ (points per trajectory vs params pieces*lam)", nl, int(table.points.shape[1]))
    require_attr_match(primitives, "Nλ (points per primitive vs params pieces*lam)", nl, lib.n_points)
    lib.require_compatible(pieces=common.pieces, lam=common.lam, horizon=common.horizon)
    if "horizon" in expert_attrs:
        require_attr_match(experts, "horizon", float(common.horizon), float(expert_attrs["horizon"]))
    require_attr_match(primitives, "number of labelled trajectories (assignment rows vs experts rows)", len(table), int(lib.assignment.shape[0]))
    if len(table) == 0:
        raise ArtifactError(f"{experts}: no trajectories; nothing to render")
    if table.world.size and (int(table.world.min()) < 0 or int(table.world.max()) >= n_worlds):
        raise ArtifactError(f"{experts}: world index {int(table.world.max())} outside the {n_worlds} worlds of {worlds}")


# --------------------------------------------------------------------------- rendering tasks


# Fields with their docstrings (model/config.py's InputNorm has the same shape): fields, not shared logic,
# so `duplicates` pairs them and they stay.
@dataclass(frozen=True)
class RenderTask:
    """The rows of one world for one worker: poses in, uint16 images out."""

    worlds_path: str
    """Worlds file (opened by the worker itself)."""
    world_index: int
    """Index in the worlds file's sorted names."""
    camera: Camera
    """Camera model."""
    renderer: str
    """'pybullet' or 'open3d'."""
    rows: np.ndarray
    """(n,) experts rows (seed the augmentation)."""
    positions: np.ndarray
    """(n, 3) camera body positions (world)."""
    quaternions: np.ndarray
    """(n, 4) camera body attitudes x y z w (world)."""
    depth_noise_std: float = 0.0
    """Augmentation: depth noise std at 1 m (grows with depth²); 0 off."""
    dropout: float = 0.0
    """Augmentation: pixel dropout probability; 0 off."""
    seed: int = 0
    """Augmentation seed."""


def load_world(path: str | os.PathLike, index: int) -> World:
    """World ``index`` (sorted-name order) of a worlds file, reading only that group."""
    with open_artifact(path, WORLDS_SCHEMA) as f:
        names = sorted(f["worlds"].keys())
        if not 0 <= index < len(names):
            raise ArtifactError(f"{path}: no world with index {index} ({len(names)} worlds)")
        g = f["worlds"][names[index]]
        return World(columns=g["columns"][()], rings=g["rings"][()], size=g.attrs["size"])


def render_task(task: RenderTask) -> np.ndarray:
    """Render one task's rows: (n, H, W) uint16 millimetres. Builds the scene once."""
    from e2eplan.render.base import make_renderer

    world = load_world(task.worlds_path, task.world_index)
    cam = task.camera
    out = np.empty((len(task.rows), cam.height, cam.width), dtype=np.uint16)
    augment = task.depth_noise_std > 0 or task.dropout > 0
    with make_renderer(task.renderer, world, cam) as renderer:
        for i, (row, p, q) in enumerate(zip(task.rows, task.positions, task.quaternions)):
            depth = renderer.render(p, q)
            if augment:
                rng = np.random.default_rng(np.random.SeedSequence([int(task.seed), int(row)]))
                depth = augment_depth(depth, cam, rng, task.depth_noise_std, task.dropout)
            out[i] = depth_to_mm(depth, cam)
    return out


def plan_tasks(rows: np.ndarray, world: np.ndarray, max_images: int) -> list[tuple[int, np.ndarray]]:
    """Group experts rows (increasing) by world, splitting beyond ``max_images``: [(world, rows)], by world then row."""
    tasks = []
    for w in np.unique(world[rows]):
        mine = rows[world[rows] == w]
        for s in range(0, len(mine), max_images):
            tasks.append((int(w), mine[s : s + max_images]))
    return tasks


# --------------------------------------------------------------------------- the stage


def _count_worlds(path: str | os.PathLike) -> int:
    """Number of worlds of a worlds file, verified whole first (the workers then read it unverified)."""
    with open_artifact(path, WORLDS_SCHEMA, verify=True) as f:
        if "worlds" not in f:
            raise ArtifactError(f"{path}: missing group /worlds")
        return len(f["worlds"])


def main(
    params: Params,
    worlds: str | os.PathLike,
    experts: str | os.PathLike,
    primitives: str | os.PathLike,
    out: str | os.PathLike,
    *,
    workers: int = 1,
    scheduler: str | None = None,
    quiet: bool = False,
) -> Path:
    """Render one depth image per expert trajectory and write the dataset to ``out``."""
    n_worlds = _count_worlds(worlds)
    table, expert_attrs = read_experts(experts)
    lib = read_primitives(primitives)
    check_render_inputs(params, worlds, experts, primitives, table, expert_attrs, lib, n_worlds)
    data = sample_labels(table, lib.assignment)
    inputs = {"worlds": worlds, "experts": experts, "primitives": primitives}
    return write_samples(params, out, data, worlds, k=lib.k, inputs=inputs,
                         config=stage_config(params, "common", "render_dataset"),
                         workers=workers, scheduler=scheduler, quiet=quiet)


def write_samples(
    params: Params,
    out: str | os.PathLike,
    data: dict[str, np.ndarray],
    worlds: str | os.PathLike,
    *,
    k: int,
    inputs: dict[str, str | os.PathLike],
    config: dict,
    workers: int = 1,
    scheduler: str | None = None,
    quiet: bool = False,
    description: str = "render-dataset",
    attrs: dict | None = None,
) -> Path:
    """Render the depth image of every sample of ``data`` and write the dataset artifact ``out``.

    ``data`` holds every non-image dataset of the schema (:func:`sample_labels`): the camera sits
    at ``position`` with attitude ``quaternion`` in world ``world``; sample s's augmentation
    draws from (render_dataset.seed, s). The renderer, chunks, compression and augmentation are
    ``params.render_dataset``'s, the camera ``params.common.camera``; ``k`` is the library's
    size, ``attrs`` extra root attributes. The shared writer of render-dataset and aggregate."""
    cfg: RenderDatasetConfig = params.render_dataset
    cam: Camera = params.common.camera
    S, H, W = len(data["world"]), cam.height, cam.width
    chunk = max(1, min(cfg.chunk_images, S))
    block = max(chunk, (cfg.block_images + chunk - 1) // chunk * chunk)  # a whole number of chunks
    out = Path(out)
    with write_artifact(out, DATASET_SCHEMA, config=config, inputs=inputs) as f:
        depth = f.create_dataset(
            "depth",
            shape=(S, H, W),
            dtype=np.uint16,
            chunks=(chunk, H, W),
            compression="gzip" if cfg.gzip_level > 0 else None,
            compression_opts=cfg.gzip_level if cfg.gzip_level > 0 else None,
            shuffle=cfg.shuffle,
            track_times=False,
        )
        depth.attrs["depth_scale"] = DEPTH_SCALE
        n_blocks = (S + block - 1) // block
        for b, start in enumerate(range(0, S, block)):
            rows = np.arange(start, min(start + block, S))
            plan = plan_tasks(rows, data["world"], cfg.shard_images)
            tasks = [
                RenderTask(
                    worlds_path=str(worlds), world_index=w, camera=cam, renderer=cfg.renderer, rows=r,
                    positions=data["position"][r], quaternions=data["quaternion"][r],
                    depth_noise_std=cfg.depth_noise_std, dropout=cfg.dropout, seed=cfg.seed,
                )
                for w, r in plan
            ]
            desc = description if n_blocks == 1 else f"{description} {b + 1}/{n_blocks}"
            images = run_shards(
                render_task, tasks, workers=workers, scheduler=scheduler, description=desc,
                unit="images", count=len, quiet=quiet,
            )
            buf = np.empty((len(rows), H, W), dtype=np.uint16)
            for (_, r), img in zip(plan, images):
                buf[r - start] = img
            depth[start : start + len(rows)] = buf
        for name, values in data.items():
            write_dataset(f, name, values)
        for key, value in cam.attrs().items():
            f.attrs[key] = value
        f.attrs["renderer"] = cfg.renderer
        f.attrs["pieces"] = np.int64(params.common.pieces)
        f.attrs["lam"] = np.int64(params.common.lam)
        f.attrs["n_points"] = np.int64(params.common.pieces * params.common.lam)
        f.attrs["horizon"] = float(params.common.horizon)
        f.attrs["k"] = np.int64(k)
        f.attrs["samples"] = np.int64(S)
        f.attrs["attitude"] = "flatness"
        f.attrs["frame"] = "planning"
        f.attrs["augmented"] = bool(cfg.augment)
        for key, value in sorted((attrs or {}).items()):
            f.attrs[key] = value
    return out


def picture(file: Path, info: dict, sample: int | None = None):
    """Depth images beside a top view with the camera's field of view; with ``sample``, that sample
    with its labels projected into the image (reads the worlds file the dataset was rendered from)."""
    from e2eplan.render.preview import save_depth_preview, save_sample_png

    worlds = recorded_input(file, info, "worlds")
    if sample is None:
        return lambda png: save_depth_preview(file, worlds, png)
    samples = int(info["summary"]["samples"])
    if sample >= samples:
        raise ConfigError(f"--sample {sample}: {file} has samples 0..{samples - 1}")
    return lambda png: save_sample_png(file, worlds, png, sample)


STAGE = Stage(
    name="render-dataset",
    help="Render the depth image at the start of every expert trajectory, with the network's inputs and labels.",
    inputs=(WORLDS, EXPERTS, PRIMITIVES),
    output=Output(DATASET_SCHEMA.name, "dataset.h5", "Output depth dataset (schema e2eplan/dataset)."),
    sections=("common", "render_dataset"),
    main=main,
    picture=Picture(picture, help="Also write a preview: depth images beside a top view with the camera's field of view.",
                    options=("sample",)),
    sharded=True,
)
