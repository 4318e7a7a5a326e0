"""Samples of one split in memory, with each sample's obstacles in its local frame (DESIGN §6, §7).

Order of calls: :func:`check_dataset` (dataset, primitives and worlds belong together) →
:func:`primitive_mask` (which primitives the network may choose) → :func:`load_split` per split
→ :class:`SampleSet` batches.

Frames: inputs and labels are in the sample's planning frame (origin the start position, x along
the start yaw, z up). The *local obstacle frame* has the planning axes and its origin on the
ground below the robot: p_local = p_plan + (0, 0, z_start). The sample's obstacles (only those
that can matter, see :func:`region_radius`) are moved into it once, at load time, so the
safety loss and the exact cube check never rotate anything per step.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass

import numpy as np
import torch

from e2eplan.artifacts import open_artifact
from e2eplan.errors import ArtifactError
from e2eplan.expert.io import SPLIT_CODES
from e2eplan.frames import planning_yaw  # noqa: F401  (re-exported: one copy, in e2eplan.frames)
from e2eplan.geometry import World
from e2eplan.geometry.sdf_torch import pad_worlds
from e2eplan.primitives.io import PrimitiveLibrary
from e2eplan.render.camera import Camera
from e2eplan.render.dataset_io import DATASET_SCHEMA, DepthDataset, read_dataset
from e2eplan.train.config import Unseen
from e2eplan.world.io import WORLDS_SCHEMA, read_worlds


# --------------------------------------------------------------------------- the obstacles near a sample


def region_radius(primitives: np.ndarray, max_offset: float, h_max: float, drone_radius: float) -> float:
    """Radius (m) around the start beyond which no obstacle can touch any cube the network can output.

    A cube centre lies within √3·max_offset of a primitive point; every point of the cube (and
    every octant centre of the safety loss, with its margin) within √3·h_max of that; an obstacle
    farther than r from all of them neither meets an inflated cube nor changes the safety loss.
    """
    reach = float(np.linalg.norm(primitives, axis=-1).max()) if primitives.size else 0.0
    return reach + math.sqrt(3.0) * (max_offset + h_max) + drone_radius + 0.5


def local_obstacles(world: World, position: np.ndarray, yaw: float, radius: float) -> World:
    """The obstacles of ``world`` within ``radius`` (m) of ``position``, in the local obstacle frame.

    Columns and rings keep their radii; their horizontal positions are rotated by −ψ about the
    start and rings' yaws become yaw − ψ; heights stay world heights (the frame's origin is on the
    ground), so the ground and the ceiling are unchanged.
    """
    c, s = math.cos(yaw), math.sin(yaw)
    px, py = float(position[0]), float(position[1])

    def to_local(x, y):
        dx, dy = x - px, y - py
        return c * dx + s * dy, -s * dx + c * dy

    cols = world.columns.copy()
    if len(cols):
        cols[:, 0], cols[:, 1] = to_local(cols[:, 0], cols[:, 1])
        cols = cols[np.hypot(cols[:, 0], cols[:, 1]) - cols[:, 2] <= radius]
    rings = world.rings.copy()
    if len(rings):
        rings[:, 0], rings[:, 1] = to_local(rings[:, 0], rings[:, 1])
        rings[:, 3] = rings[:, 3] - yaw
        d = np.linalg.norm(rings[:, :3] - np.array([0.0, 0.0, float(position[2])]), axis=1)
        rings = rings[d - rings[:, 4] - rings[:, 5] <= radius]
    return World(columns=cols, rings=rings, size=world.size)


# --------------------------------------------------------------------------- primitives


def seen_primitives(primitives: np.ndarray, camera: Camera, margin_deg: float = 0.0) -> np.ndarray:
    """(K,) bool: the primitive's end (planning frame) lies within hfov/2 + margin of the camera axis, horizontally."""
    end = np.asarray(primitives)[:, -1, :]
    bearing = np.degrees(np.abs(np.arctan2(end[:, 1], end[:, 0])))
    return bearing <= camera.hfov_deg / 2.0 + margin_deg


def primitive_mask(lib: PrimitiveLibrary, camera: Camera, policy: Unseen, margin_deg: float, min_count: int) -> np.ndarray:
    """(K,) bool: the primitives the network may choose (all with 'keep'; seen and not rare with 'drop')."""
    if policy is Unseen.KEEP:
        return np.ones(lib.k, dtype=bool)
    mask = seen_primitives(lib.primitives, camera, margin_deg) & (lib.counts >= min_count)
    if not mask.any():
        raise ArtifactError(f"{lib.path}: with train.unseen='drop' no primitive is left (none is seen and has {min_count}+ train trajectories)")
    return mask


# --------------------------------------------------------------------------- inputs


def _inputs_attr(path: str | os.PathLike, schema) -> tuple[dict, str]:
    with open_artifact(path, schema) as f:
        return json.loads(f.attrs.get("inputs", "{}")), str(f.attrs.get("content_sha256", ""))


def check_dataset(dataset: str | os.PathLike, lib: PrimitiveLibrary, worlds: str | os.PathLike, *, pieces: int, lam: int, horizon: float) -> None:
    """Refuse inputs that do not belong together, naming the setting (one-line ArtifactError).

    The library must have the dataset's K and Nλ and be the very primitives file the dataset was
    rendered with (content hash); the worlds file must be the dataset's; the dataset needs train
    and val samples; the common settings (pieces, λ, horizon) must match.
    """
    check_datasets([dataset], lib, worlds, pieces=pieces, lam=lam, horizon=horizon)


def _check_one(dataset: str | os.PathLike, lib: PrimitiveLibrary, worlds: str | os.PathLike, *, pieces: int, lam: int, horizon: float) -> np.ndarray:
    """The checks of one dataset against the library and the worlds → its split codes (S,)."""
    from e2eplan.artifacts import require_attr_match

    inputs, _ = _inputs_attr(dataset, DATASET_SCHEMA)
    with open_artifact(dataset, DATASET_SCHEMA) as f:
        k, n_points, d_horizon = int(f.attrs["k"]), int(f.attrs["n_points"]), float(f.attrs["horizon"])
        split = f["split"][()]
    require_attr_match(lib.path, "K (primitives) against the dataset's", k, lib.k)
    require_attr_match(lib.path, "Nλ (points per primitive) against the dataset's", n_points, lib.n_points)
    lib.require_compatible(pieces=pieces, lam=lam, horizon=horizon)
    require_attr_match(dataset, "horizon", float(horizon), d_horizon)
    want = (inputs.get("primitives") or {}).get("content_sha256")
    with open_artifact(lib.path, "e2eplan/primitives") as f:
        have = str(f.attrs.get("content_sha256", ""))
    if want and want != have:
        raise ArtifactError(f"{lib.path}: not the primitives the dataset {dataset} was rendered with (content hash {have[:12]}…, dataset names {want[:12]}…)")
    want_w = (inputs.get("worlds") or {}).get("content_sha256")
    _, have_w = _inputs_attr(worlds, WORLDS_SCHEMA)
    if want_w and want_w != have_w:
        raise ArtifactError(f"{worlds}: not the worlds the dataset {dataset} was rendered from (content hash {have_w[:12]}…, dataset names {want_w[:12]}…)")
    return split


def _camera_of(dataset: str | os.PathLike) -> Camera:
    from e2eplan.render.dataset_io import dataset_camera

    with open_artifact(dataset, DATASET_SCHEMA) as f:
        return dataset_camera(f)


def check_datasets(datasets: list, lib: PrimitiveLibrary, worlds: str | os.PathLike, *, pieces: int, lam: int, horizon: float) -> None:
    """:func:`check_dataset` for several datasets trained on together (``train --dataset A --dataset B``):
    each against the library and the worlds; all with the first one's camera; train and val
    samples in the union."""
    if not datasets:
        raise ArtifactError("train: no --dataset given")
    splits = [_check_one(d, lib, worlds, pieces=pieces, lam=lam, horizon=horizon) for d in datasets]
    seen: dict[str, str | os.PathLike] = {}
    for d in datasets:
        _, content = _inputs_attr(d, DATASET_SCHEMA)
        if content in seen:
            raise ArtifactError(f"{d}: the same dataset as {seen[content]} (content hash {content[:12]}…); each is given once")
        seen[content] = d
    first = _camera_of(datasets[0])
    for d in datasets[1:]:
        cam = _camera_of(d)
        for name in ("width", "height", "hfov_deg", "near", "far"):
            if getattr(cam, name) != getattr(first, name):
                raise ArtifactError(f"{d}: incompatible camera {name}: {datasets[0]} has {getattr(first, name)}, this one {getattr(cam, name)}")
    union = np.concatenate(splits)
    for name in ("train", "val"):
        if not np.any(union == SPLIT_CODES[name]):
            where = datasets[0] if len(datasets) == 1 else "the datasets " + ", ".join(str(d) for d in datasets)
            raise ArtifactError(f"{where}: no {name} samples (split code {SPLIT_CODES[name]}); training needs train and val splits")


def check_splits_by_world(data: DepthDataset, splits: list[str], where: str | os.PathLike) -> None:
    """Refuse samples whose split is not their world's (splits stay by world: nothing of a val or
    test world may be trained on). ``splits`` (n_worlds,) the worlds file's split names."""
    if not len(data):
        return
    if int(data.world.max()) >= len(splits) or int(data.world.min()) < 0:
        raise ArtifactError(f"{where}: world index {int(data.world.max())} outside the {len(splits)} worlds")
    want = np.array([SPLIT_CODES[s] for s in splits], dtype=np.int64)[data.world]
    bad = np.flatnonzero(want != data.split)
    if bad.size:
        s = int(bad[0])
        raise ArtifactError(f"{where}: sample {s} is marked split {int(data.split[s])} but its world {int(data.world[s])} is a "
                            f"{splits[int(data.world[s])]} world; splits stay by world")


def concat_datasets(parts: list[DepthDataset]) -> DepthDataset:
    """Samples of several datasets (same camera and depth scale) one after the other."""
    if len(parts) == 1:
        return parts[0]
    from dataclasses import fields as dc_fields

    arrays = {}
    for fl in dc_fields(DepthDataset):
        if fl.name in ("camera", "depth_scale"):
            continue
        values = [getattr(p, fl.name) for p in parts]
        arrays[fl.name] = None if any(v is None for v in values) else np.concatenate(values)
    return DepthDataset(**arrays, camera=parts[0].camera, depth_scale=parts[0].depth_scale)


# --------------------------------------------------------------------------- samples


@dataclass
class SampleSet(torch.utils.data.Dataset):
    """One split's samples as tensors (float32 unless noted); index rows with :meth:`batch`."""

    rows: np.ndarray
    """(S,) row of each sample in dataset.h5."""
    depth_mm: torch.Tensor
    """(S, H, W) depth in stored units (millimetres), int16 when it fits (half the memory of int32), else int32."""
    velocity: torch.Tensor
    """(S, 3) planning frame."""
    acceleration: torch.Tensor
    """(S, 3) planning frame."""
    goal: torch.Tensor
    """(S, 3) planning frame."""
    label_primitive: torch.Tensor
    """(S,) int64."""
    label_points: torch.Tensor
    """(S, Nλ, 3) planning frame."""
    z_start: torch.Tensor
    """(S,) start height (m): planning → local obstacle frame is + (0, 0, z_start)."""
    obstacles: tuple[torch.Tensor, ...]
    """Padded local obstacles (columns (S, n, 4), col_mask (S, n), rings (S, m, 6), ring_mask (S, m), size (S, 3))."""
    local_worlds: list[World]
    """Each sample's local obstacles (numpy, for the exact cube check)."""
    depth_scale: float
    """Metres per depth unit."""

    def __len__(self) -> int:
        return int(self.rows.shape[0])

    def __getitem__(self, i: int) -> dict:
        return self.batch(np.array([i]))

    def batch(self, idx: np.ndarray | torch.Tensor, device: torch.device | str = "cpu") -> dict[str, torch.Tensor | tuple]:
        """The samples ``idx`` as a dict of tensors on ``device`` (depth in metres)."""
        idx = torch.as_tensor(np.asarray(idx), dtype=torch.long)
        out = {
            "depth": self.depth_mm[idx].to(torch.float32) * self.depth_scale,
            "velocity": self.velocity[idx], "acceleration": self.acceleration[idx], "goal": self.goal[idx],
            "label_primitive": self.label_primitive[idx], "label_points": self.label_points[idx],
            "z_start": self.z_start[idx],
        }
        out = {k: v.to(device) for k, v in out.items()}
        out["obstacles"] = tuple(t[idx].to(device) for t in self.obstacles)
        return out


def load_split(data: DepthDataset, split: str, worlds: list[World], radius: float, keep: np.ndarray | None = None) -> SampleSet:
    """The samples of ``split`` (whose label primitive is in ``keep`` (K,) bool, if given) as a :class:`SampleSet`."""
    rows = np.flatnonzero(data.split == SPLIT_CODES[split])
    if keep is not None:
        rows = rows[keep[data.label_primitive[rows]]]
    yaw = planning_yaw(data.quaternion[rows])
    local = [local_obstacles(worlds[int(data.world[r])], data.position[r], float(y), radius) for r, y in zip(rows, yaw)]
    if local:
        obstacles = pad_worlds(local, dtype=torch.float32)
    else:
        obstacles = (torch.zeros(0, 0, 4), torch.zeros(0, 0, dtype=torch.bool), torch.zeros(0, 0, 6), torch.zeros(0, 0, dtype=torch.bool), torch.zeros(0, 3))
    f32 = lambda a: torch.as_tensor(np.ascontiguousarray(a), dtype=torch.float32)  # noqa: E731
    depth = data.depth[rows] if data.depth is not None else np.zeros((len(rows), data.camera.height, data.camera.width), np.uint16)
    return SampleSet(
        rows=rows,
        depth_mm=torch.as_tensor(depth.astype(np.int16 if depth.size == 0 or int(depth.max()) < 2**15 else np.int32)),
        velocity=f32(data.velocity[rows]), acceleration=f32(data.acceleration[rows]), goal=f32(data.goal[rows]),
        label_primitive=torch.as_tensor(data.label_primitive[rows].astype(np.int64)),
        label_points=f32(data.label_points[rows]),
        z_start=f32(data.position[rows, 2]),
        obstacles=obstacles, local_worlds=local, depth_scale=float(data.depth_scale),
    )


def read_inputs(dataset, worlds: str | os.PathLike) -> tuple[DepthDataset, list[World]]:
    """The dataset (with images; several given as a list: concatenated in order) and the worlds in
    the datasets' index order. Every sample's split must be its world's (:func:`check_splits_by_world`)."""
    paths = [dataset] if isinstance(dataset, (str, os.PathLike)) else list(dataset)
    records = read_worlds(worlds)
    parts = []
    for path in paths:
        part = read_dataset(path)
        if parts and not np.isclose(part.depth_scale, parts[0].depth_scale):
            raise ArtifactError(f"{path}: depth scale {part.depth_scale}, {paths[0]} has {parts[0].depth_scale}")
        check_splits_by_world(part, [r.split for r in records], path)
        parts.append(part)
    return concat_datasets(parts), [rec.world for rec in records]
