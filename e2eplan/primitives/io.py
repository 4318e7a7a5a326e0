"""The primitives artifact (schema ``e2eplan/primitives``, DESIGN §5): schema, writer and reader.

Datasets: ``primitives`` (K, Nλ, 3) planning frame, normalised; ``counts`` (K,) train rows per
primitive; ``assignment`` (M,) label of each experts row (nearest primitive, all splits);
``distance`` (M,) RMS over the Nλ points (m) of each row to its primitive; ``split`` (M,) the
row's split code (0 train, 1 val, 2 test), copied from the experts file.
Root attributes: ``k``, ``horizon``, ``inertia`` (m², over train rows), ``normalisation``
(``"end_distance"``), ``min_end_distance``, ``pieces``, ``lam``, ``n_points`` (= pieces·lam),
``frame`` (``"planning"``), ``trajectories`` (M), ``train_trajectories``,
``mean_rms_distance`` (m, train rows) and ``mean_rms_distance_all`` (m, all rows).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from e2eplan.artifacts import DatasetSpec, Schema, open_artifact, register_schema, require_attr_match
from e2eplan.errors import ArtifactError
from e2eplan.primitives.features import NORMALISATION, nearest_primitive, primitive_features

DATASETS = {
    "primitives": DatasetSpec("f", ("K", "NL", 3)),
    "counts": DatasetSpec("iu", ("K",)),
    "assignment": DatasetSpec("iu", ("M",)),
    "distance": DatasetSpec("f", ("M",)),
    "split": DatasetSpec("iu", ("M",)),
}

ROOT_ATTRS = (
    "k", "horizon", "inertia", "normalisation", "min_end_distance", "pieces", "lam", "n_points", "frame",
    "trajectories", "train_trajectories", "mean_rms_distance", "mean_rms_distance_all",
)


def _validate(f: h5py.File) -> list[str]:
    problems = [f"missing root attribute '{a}'" for a in ROOT_ATTRS if a not in f.attrs]
    if problems:
        return problems
    prims, counts = f["primitives"][()], f["counts"][()]
    assignment, split = f["assignment"][()], f["split"][()]
    k = prims.shape[0]
    if int(f.attrs["k"]) != k:
        problems.append(f"attribute k = {int(f.attrs['k'])}, but primitives has {k}")
    if prims.shape[1] != int(f.attrs["pieces"]) * int(f.attrs["lam"]):
        problems.append(f"primitives has {prims.shape[1]} points, pieces*lam = {int(f.attrs['pieces']) * int(f.attrs['lam'])}")
    if not np.all(np.isfinite(prims)):
        problems.append("primitives has non-finite values")
    if str(f.attrs["normalisation"]) != NORMALISATION:
        problems.append(f"unknown normalisation {f.attrs['normalisation']!r} (this e2eplan knows {NORMALISATION!r})")
    if assignment.size and (assignment.min() < 0 or assignment.max() >= k):
        problems.append(f"assignment has labels outside [0, {k})")
    elif not np.array_equal(np.bincount(assignment[split == 0], minlength=k), counts):
        problems.append("counts do not match the train rows' assignment")
    distance = f["distance"][()]
    if distance.size and not (np.all(np.isfinite(distance)) and np.all(distance >= 0)):
        problems.append("distance has non-finite or negative values")
    if assignment.shape != split.shape:
        problems.append(f"assignment has {assignment.shape[0]} rows, split has {split.shape[0]}")
    elif split.size and not np.all(np.isin(split, (0, 1, 2))):
        problems.append("split has codes other than 0, 1, 2")
    for name in ("horizon", "inertia", "min_end_distance", "mean_rms_distance", "mean_rms_distance_all"):
        if not np.isfinite(float(f.attrs[name])):
            problems.append(f"root attribute '{name}' is not finite")
    if np.any(np.diff(counts) > 0):
        problems.append("primitives are not sorted by count (descending)")
    if int(counts.sum()) != int(f.attrs["train_trajectories"]):
        problems.append(f"counts sum to {int(counts.sum())}, train_trajectories = {int(f.attrs['train_trajectories'])}")
    return problems


def _summarize(f: h5py.File) -> dict[str, Any]:
    counts = f["counts"][()]
    return {
        "k": int(f.attrs["k"]),
        "n_points": int(f.attrs["n_points"]),
        "horizon": float(f.attrs["horizon"]),
        "normalisation": str(f.attrs["normalisation"]),
        "trajectories": int(f.attrs["trajectories"]),
        "train_trajectories": int(f.attrs["train_trajectories"]),
        "inertia": float(f.attrs["inertia"]),
        "smallest_cluster": int(counts.min()) if counts.size else 0,
        "largest_cluster": int(counts.max()) if counts.size else 0,
        "empty_clusters": int(np.sum(counts == 0)),
        "mean_rms_distance_m": float(f.attrs["mean_rms_distance"]),
        "mean_rms_distance_all_m": float(f.attrs["mean_rms_distance_all"]),
    }


PRIMITIVES_SCHEMA = register_schema(
    Schema(name="e2eplan/primitives", version=1, datasets=DATASETS, validate=_validate, summarize=_summarize)
)


@dataclass(frozen=True)
class PrimitiveLibrary:
    """A primitives artifact in memory, with the transform that maps expert chains onto it."""

    primitives: np.ndarray
    """(K, Nλ, 3) primitive chains in the planning frame (end distance normalised to ``horizon``)."""
    counts: np.ndarray
    """(K,) train rows per primitive (non-increasing)."""
    assignment: np.ndarray
    """(M,) label of each row of the experts file the library was built from."""
    distance: np.ndarray
    """(M,) RMS over the Nλ points (m) of each experts row to its primitive."""
    split: np.ndarray
    """(M,) split code of each experts row (0 train, 1 val, 2 test)."""
    k: int
    """Number of primitives K."""
    horizon: float
    """Horizon D (m) the chains' end distance was normalised to."""
    inertia: float
    """Σ over train rows of the summed squared distance to their primitive (m²)."""
    normalisation: str
    """Name of the normalisation (``"end_distance"``)."""
    min_end_distance: float
    """Chains ending closer than this (m) were left unscaled."""
    pieces: int
    """MINCO pieces N of the experts."""
    lam: int
    """Constraint points per piece λ."""
    path: str = ""
    """File the library was read from (for error messages)."""

    @property
    def n_points(self) -> int:
        """Nλ, constraint points per chain."""
        return int(self.primitives.shape[1])

    def features(self, points_world: np.ndarray, start_position: np.ndarray, start_yaw: np.ndarray) -> np.ndarray:
        """World chains (M, Nλ, 3) → this library's feature space (M, Nλ, 3), the same transform it was built with."""
        return primitive_features(points_world, start_position, start_yaw, self.horizon, min_end_distance=self.min_end_distance)

    def label(self, points_plan: np.ndarray) -> np.ndarray:
        """Nearest primitive (M,) of normalised planning-frame chains (M, Nλ, 3)."""
        return nearest_primitive(points_plan, self.primitives)[0]

    def require_compatible(self, *, pieces: int, lam: int, horizon: float | None = None) -> None:
        """Refuse a library built with another Nλ (pieces·lam), pieces, λ or horizon (one-line ArtifactError)."""
        where = self.path or "primitives"
        require_attr_match(where, "Nλ (pieces*lam)", pieces * lam, self.n_points)
        require_attr_match(where, "pieces", pieces, self.pieces)
        require_attr_match(where, "lam", lam, self.lam)
        if horizon is not None:
            require_attr_match(where, "horizon", float(horizon), self.horizon)


def read_primitives(path: str | os.PathLike) -> PrimitiveLibrary:
    """Read a primitives artifact (schema, version, values and stored hashes verified; one-line
    ArtifactError otherwise)."""
    with open_artifact(path, PRIMITIVES_SCHEMA, verify=True) as f:
        missing = [name for name in DATASETS if name not in f]
        if missing:
            raise ArtifactError(f"{path}: missing dataset {missing[0]}")
        absent = [a for a in ROOT_ATTRS if a not in f.attrs]
        if absent:
            raise ArtifactError(f"{path}: missing root attribute '{absent[0]}'")
        normalisation = str(f.attrs["normalisation"])
        if normalisation != NORMALISATION:
            raise ArtifactError(f"{path}: unknown normalisation: expected {NORMALISATION}, found {normalisation}")
        lib = PrimitiveLibrary(
            primitives=f["primitives"][()].astype(np.float64),
            counts=f["counts"][()].astype(np.int64),
            assignment=f["assignment"][()].astype(np.int64),
            distance=f["distance"][()].astype(np.float64),
            split=f["split"][()].astype(np.int8),
            k=int(f.attrs["k"]),
            horizon=float(f.attrs["horizon"]),
            inertia=float(f.attrs["inertia"]),
            normalisation=normalisation,
            min_end_distance=float(f.attrs["min_end_distance"]),
            pieces=int(f.attrs["pieces"]),
            lam=int(f.attrs["lam"]),
            path=str(Path(path)),
        )
    if lib.primitives.shape[0] != lib.k:
        raise ArtifactError(f"{path}: inconsistent k: expected {lib.k}, found {lib.primitives.shape[0]} primitives")
    return lib
