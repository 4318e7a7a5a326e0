"""The depth dataset artifact (schema ``e2eplan/dataset``, DESIGN §6): schema, quantisation, reader.

One sample per expert trajectory, in experts-row order (``expert[s] = s`` for a full render):

- ``depth`` (S, H, W) uint16 millimetres (dataset attribute ``depth_scale`` = 0.001 m per unit),
  z-depth along the optical axis clipped to [near, far], no return = far; chunks of
  ``chunk_images`` images, gzip (+ shuffle);
- ``velocity``, ``acceleration``, ``goal`` (S, 3) in the sample's planning frame (origin the start
  position, x along the start yaw, z up);
- ``position`` (S, 3) and ``quaternion`` (S, 4, x y z w) of the camera body in the world: the
  start position and the *flatness* attitude of the start acceleration and yaw
  (:func:`e2eplan.frames.flatness_quaternion`), so the camera tilts as the real drone would;
- ``world`` (S,) index into the worlds file's sorted names, ``expert`` (S,) row in experts.h5
  (:data:`NO_EXPERT_ROW` = -1 for a state labelled online by ``e2eplan aggregate``),
  ``split`` (S,) 0 train, 1 val, 2 test;
- ``label_primitive`` (S,) the primitives file's ``assignment`` of the row;
  ``label_points`` (S, Nλ, 3) and ``label_box_center`` (S, Nλ, 3) planning frame
  (:func:`e2eplan.frames.world_to_planning` with the start position and yaw, the transform
  build-primitives uses); ``label_box_half`` (S, Nλ) = :func:`e2eplan.frames.cube_half_in_planning`.

Root attributes: the camera (``width``, ``height``, ``hfov_deg``, ``near``, ``far``, ``fx``,
``fy``, ``cx``, ``cy``), ``renderer``, ``pieces``, ``lam``, ``n_points``, ``horizon``, ``k``
(primitives), ``samples``, ``attitude`` (``"flatness"``), ``frame`` (``"planning"``),
``augmented`` (bool); an aggregated set adds ``source`` (``"aggregate"``) and ``round``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, fields
from typing import Any

import h5py
import numpy as np

from e2eplan.artifacts import DatasetSpec, Schema, dataset_problems, open_artifact, register_schema, verify_objects
from e2eplan.errors import ArtifactError
from e2eplan.render.camera import MAX_DEPTH_MM, Camera, camera_from_attrs

NO_EXPERT_ROW = -1
"""``expert`` of a sample that is no row of an experts file: a state the learned planner visited,
labelled by the expert online (``e2eplan aggregate``)."""
DEPTH_SCALE = 0.001
"""Metres per unit of the stored uint16 depth (millimetres)."""
CAMERA_ATTRS = ("width", "height", "hfov_deg", "near", "far", "fx", "fy", "cx", "cy")
"""Root attributes that describe the camera."""
ROOT_ATTRS = CAMERA_ATTRS + ("renderer", "pieces", "lam", "n_points", "horizon", "k", "samples", "attitude", "frame")
"""Root attributes every dataset carries (besides provenance)."""

DATASETS = {
    "depth": DatasetSpec("u", ("S", "H", "W")),
    "velocity": DatasetSpec("f", ("S", 3)),
    "acceleration": DatasetSpec("f", ("S", 3)),
    "goal": DatasetSpec("f", ("S", 3)),
    "position": DatasetSpec("f", ("S", 3)),
    "quaternion": DatasetSpec("f", ("S", 4)),
    "world": DatasetSpec("iu", ("S",)),
    "expert": DatasetSpec("iu", ("S",)),
    "split": DatasetSpec("iu", ("S",)),
    "label_primitive": DatasetSpec("iu", ("S",)),
    "label_points": DatasetSpec("f", ("S", "NL", 3)),
    "label_box_center": DatasetSpec("f", ("S", "NL", 3)),
    "label_box_half": DatasetSpec("f", ("S", "NL")),
}

_SUMMARY_BLOCK = 1024
"""Images read at a time by the summary (it covers every image)."""


def depth_to_mm(depth_m: np.ndarray, camera: Camera) -> np.ndarray:
    """Depth (..., H, W) metres → uint16 millimetres (sanitised to [near, far] first, rounded)."""
    d = camera.sanitize_depth(depth_m).astype(np.float64)
    return np.clip(np.rint(d / DEPTH_SCALE), 0, MAX_DEPTH_MM).astype(np.uint16)


def depth_to_metres(depth_mm: np.ndarray, depth_scale: float = DEPTH_SCALE) -> np.ndarray:
    """Stored depth (..., H, W) uint16 → float32 metres."""
    return np.asarray(depth_mm).astype(np.float32) * np.float32(depth_scale)


# --------------------------------------------------------------------------- schema


def _validate(f: h5py.File) -> list[str]:
    problems = [f"missing root attribute '{a}'" for a in ROOT_ATTRS if a not in f.attrs]
    if problems:
        return problems
    depth = f["depth"]
    scale = depth.attrs.get("depth_scale")
    if scale is None or not np.isclose(float(scale), DEPTH_SCALE):
        problems.append(f"depth: attribute depth_scale is {scale}, expected {DEPTH_SCALE}")
    H, W = int(f.attrs["height"]), int(f.attrs["width"])
    if depth.shape[1:] != (H, W):
        problems.append(f"depth: images are {depth.shape[1]}x{depth.shape[2]} (HxW), camera attributes say {H}x{W}")
    nl = int(f.attrs["n_points"])
    if f["label_points"].shape[1] != nl:
        problems.append(f"label_points has {f['label_points'].shape[1]} points, attribute n_points = {nl}")
    if int(f.attrs["samples"]) != depth.shape[0]:
        problems.append(f"attribute samples = {int(f.attrs['samples'])}, depth has {depth.shape[0]} images")
    far_mm = int(round(float(f.attrs["far"]) / DEPTH_SCALE))
    near_mm = int(round(float(f.attrs["near"]) / DEPTH_SCALE))
    for s in range(0, depth.shape[0], 1024):
        block = depth[s : s + 1024]
        if block.size and (block.max() > far_mm or block.min() < near_mm):
            problems.append(f"depth: values outside [near, far] = [{near_mm}, {far_mm}] mm in images {s}..")
            break
    for name in ("velocity", "acceleration", "goal", "position", "quaternion", "label_points", "label_box_center", "label_box_half"):
        data = f[name][()]
        if data.size and not np.all(np.isfinite(data)):
            problems.append(f"{name} has non-finite values")
    q = f["quaternion"][()]
    if q.size and np.any(np.abs(np.linalg.norm(q, axis=1) - 1.0) > 1e-6):
        problems.append("quaternion rows are not unit quaternions")
    split = f["split"][()]
    if split.size and not np.all(np.isin(split, (0, 1, 2))):
        problems.append("split has codes other than 0, 1, 2")
    idx = f["world"][()]
    if idx.size and idx.min() < 0:
        problems.append("world has negative indices")
    idx = f["expert"][()]
    if idx.size and idx.min() < NO_EXPERT_ROW:
        problems.append(f"expert has indices below {NO_EXPERT_ROW}")
    lab = f["label_primitive"][()]
    k = int(f.attrs["k"])
    if lab.size and (lab.min() < 0 or lab.max() >= k):
        problems.append(f"label_primitive outside [0, k = {k})")
    if f["label_box_half"].size and np.any(f["label_box_half"][()] < 0):
        problems.append("label_box_half has negative half sides")
    return problems


def _summarize(f: h5py.File) -> dict[str, Any]:
    depth = f["depth"]
    S = int(depth.shape[0])
    split = f["split"][()]
    far_mm = int(round(float(f.attrs["far"]) / DEPTH_SCALE))
    total = returns_far = 0
    depth_sum = 0.0
    for s in range(0, S, _SUMMARY_BLOCK):  # every image, a block at a time
        block = depth[s : s + _SUMMARY_BLOCK]
        depth_sum += float(block.sum(dtype=np.float64))
        returns_far += int(np.count_nonzero(block >= far_mm))
        total += block.size
    storage = int(depth.id.get_storage_size())
    return {
        "samples": S,
        "by_split": {name: int(np.sum(split == code)) for name, code in (("train", 0), ("val", 1), ("test", 2))},
        "image": {"width": int(f.attrs["width"]), "height": int(f.attrs["height"]), "hfov_deg": float(f.attrs["hfov_deg"])},
        "renderer": str(f.attrs["renderer"]),
        "worlds": int(np.unique(f["world"][()]).size),
        "primitives_used": int(np.unique(f["label_primitive"][()]).size),
        "k": int(f.attrs["k"]),
        "n_points": int(f.attrs["n_points"]),
        "depth_bytes_per_image": storage / S if S else 0.0,
        "mean_depth_m": depth_sum * float(depth.attrs.get("depth_scale", DEPTH_SCALE)) / total if total else None,
        "no_return_fraction": returns_far / total if total else None,
    }


DATASET_SCHEMA = register_schema(
    Schema(name="e2eplan/dataset", version=1, datasets=DATASETS, validate=_validate, summarize=_summarize)
)


# --------------------------------------------------------------------------- reading


@dataclass
class DepthDataset:
    """Samples of a dataset file in memory (shapes as the module docstring; ``depth`` may be None)."""

    depth: np.ndarray | None
    """(S, H, W) uint16 millimetres, or None when read without images."""
    velocity: np.ndarray
    """(S, 3) planning frame, m/s."""
    acceleration: np.ndarray
    """(S, 3) planning frame, m/s²."""
    goal: np.ndarray
    """(S, 3) local goal, planning frame."""
    position: np.ndarray
    """(S, 3) camera body position in the world."""
    quaternion: np.ndarray
    """(S, 4) x y z w camera body attitude in the world (flatness attitude)."""
    world: np.ndarray
    """(S,) world index (sorted names of the worlds file)."""
    expert: np.ndarray
    """(S,) row in experts.h5 (-1: labelled online by aggregate)."""
    split: np.ndarray
    """(S,) 0 train, 1 val, 2 test."""
    label_primitive: np.ndarray
    """(S,) primitive label."""
    label_points: np.ndarray
    """(S, Nλ, 3) expert constraint points, planning frame."""
    label_box_center: np.ndarray
    """(S, Nλ, 3) expert box centres, planning frame."""
    label_box_half: np.ndarray
    """(S, Nλ) half side of the largest planning-aligned cube in each expert box."""
    camera: Camera
    """The camera the images were rendered with."""
    depth_scale: float = DEPTH_SCALE
    """Metres per stored depth unit."""

    def __len__(self) -> int:
        return int(self.expert.shape[0])

    def depth_m(self, index: int | slice | np.ndarray = slice(None)) -> np.ndarray:
        """Depth images (…, H, W) float32 metres."""
        if self.depth is None:
            raise ValueError("dataset was read without depth images (read_dataset(..., depth=True))")
        return depth_to_metres(self.depth[index], self.depth_scale)


def open_dataset(path: str | os.PathLike) -> h5py.File:
    """Open a dataset file read-only after checking its schema, every dataset's shape and dtype
    and the camera attributes (caller closes; lazy access: values are verified by :func:`read_dataset`)."""
    f = open_artifact(path, DATASET_SCHEMA)
    missing = [name for name in DATASETS if name not in f] + [a for a in CAMERA_ATTRS if a not in f.attrs]
    if missing:
        f.close()
        raise ArtifactError(f"{path}: missing {missing[0]}")
    problems = dataset_problems(f, DATASET_SCHEMA)
    if problems:
        f.close()
        raise ArtifactError(f"{path}: {problems[0]}")
    return f


def dataset_camera(f: h5py.File) -> Camera:
    """The camera stored in an open dataset file's root attributes."""
    return camera_from_attrs(f.attrs)


def read_dataset(
    path: str | os.PathLike, *, depth: bool = True, rows: np.ndarray | slice | None = None
) -> DepthDataset:
    """Read a dataset file (all samples, or ``rows``: a slice or increasing indices); ``depth=False`` skips images.

    Every dataset read whole is verified against the hash stored when the file was written (the
    labels and poses always are; the images when all are read), and the labels must be finite:
    a changed file is refused by name (ArtifactError)."""
    index = slice(None) if rows is None else rows
    with open_dataset(path) as f:
        arrays: dict[str, Any] = {}
        whole: dict[str, np.ndarray] = {}
        for fl in fields(DepthDataset):
            if fl.name in DATASETS:
                if fl.name == "depth" and not (depth and rows is None):
                    arrays[fl.name] = f["depth"][index] if depth else None
                    continue
                try:
                    whole[fl.name] = f[fl.name][()]
                except OSError:
                    raise ArtifactError(f"{path}: dataset {fl.name} is unreadable; corrupt file?") from None
                arrays[fl.name] = whole[fl.name] if rows is None else whole[fl.name][index]
        verify_objects(f, path, whole)
        bad = [n for n, a in whole.items() if a.dtype.kind == "f" and not np.all(np.isfinite(a))]
        if bad:
            raise ArtifactError(f"{path}: dataset {bad[0]} has non-finite values")
        return DepthDataset(
            **arrays, camera=dataset_camera(f), depth_scale=float(f["depth"].attrs.get("depth_scale", DEPTH_SCALE))
        )
