"""Stage build-primitives: ``main(params, experts, out)`` writes primitives.h5 (schema e2eplan/primitives).

Every expert row's constraint points go to its start planning frame with the end distance
normalised to the horizon (:func:`~e2eplan.primitives.features.primitive_features`); the
train-split rows (split code 0) alone build the k-means library; every row (all splits) gets
the label of its nearest primitive.
"""

from __future__ import annotations

import logging
import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from e2eplan.artifacts import require_attr_match, write_artifact, write_dataset
from e2eplan.configlib import stage_config
from e2eplan.errors import ConfigError
from e2eplan.expert.io import SPLIT_CODES, read_experts
from e2eplan.expert.stage import EXPERTS
from e2eplan.primitives.features import NORMALISATION, primitive_features, rms_distance
from e2eplan.primitives.io import PRIMITIVES_SCHEMA
from e2eplan.primitives.library import build_library
from e2eplan.registry import Input, Output, Picture, Stage

if TYPE_CHECKING:  # the Params aggregate sits on top (it imports every stage's config)
    from e2eplan.config import Params

log = logging.getLogger(__name__)


def check_experts_compatible(path: str | os.PathLike, points_shape: tuple[int, ...], attrs: dict, params: Params) -> None:
    """Refuse experts recorded with another Nλ (pieces·λ), pieces, λ or horizon than ``params.common``."""
    common = params.common
    expected = common.pieces * common.lam
    require_attr_match(path, "Nλ (pieces*lam)", expected, int(points_shape[1]))
    if "pieces" in attrs and "lam" in attrs:
        require_attr_match(path, "Nλ (pieces*lam)", expected, int(attrs["pieces"]) * int(attrs["lam"]))
        require_attr_match(path, "pieces", common.pieces, int(attrs["pieces"]))
        require_attr_match(path, "lam", common.lam, int(attrs["lam"]))
    if "horizon" in attrs:
        require_attr_match(path, "horizon", float(common.horizon), float(attrs["horizon"]))


def check_k(k: int, features_train: np.ndarray, path: str | os.PathLike, warn_per_primitive: int) -> None:
    """ConfigError when K exceeds the (distinct) train rows; a one-line warning when there are few per primitive."""
    n = len(features_train)
    if k > n:
        raise ConfigError(f"build_primitives.k = {k} exceeds the {n} train-split trajectories in {path}")
    distinct = len(np.unique(features_train.reshape(n, -1), axis=0))
    if k > distinct:
        raise ConfigError(f"build_primitives.k = {k} exceeds the {distinct} distinct train-split trajectories in {path}")
    if n < warn_per_primitive * k:
        log.warning(
            "build-primitives: only %d train trajectories for k = %d primitives (fewer than %d per primitive): "
            "the library will be coarse",
            n, k, warn_per_primitive,
        )


def main(params: Params, experts: str | os.PathLike, out: str | os.PathLike, *, quiet: bool = False) -> Path:
    """Build the primitive library of the experts file ``experts`` and write it to ``out``."""
    cfg, common = params.build_primitives, params.common
    table, attrs = read_experts(experts)
    check_experts_compatible(experts, table.points.shape, attrs, params)
    features = primitive_features(
        table.points, table.start_state[:, 0, :], table.start_yaw, common.horizon, min_end_distance=cfg.min_end_distance
    )
    train_rows = np.flatnonzero(table.split == SPLIT_CODES["train"])
    check_k(cfg.k, features[train_rows], experts, cfg.warn_per_primitive)
    if not quiet:
        print(
            f"build-primitives: k-means K={cfg.k} (n_init {cfg.n_init}) on {len(train_rows)} train trajectories "
            f"of {len(table)}",
            file=sys.stderr,
        )
    lib = build_library(
        features[train_rows], features, train_rows, cfg.k,
        n_init=cfg.n_init, max_iter=cfg.max_iter, tol=cfg.tol, seed=cfg.seed,
    )
    n_points = common.pieces * common.lam
    distance = rms_distance(lib.squared_distance, n_points)
    out = Path(out)
    with write_artifact(
        out, PRIMITIVES_SCHEMA, config=stage_config(params, "common", "build_primitives"), inputs={"experts": experts}
    ) as f:
        write_dataset(f, "primitives", lib.primitives.astype(np.float64))
        write_dataset(f, "counts", lib.counts.astype(np.int64))
        write_dataset(f, "assignment", lib.assignment.astype(np.int32))
        write_dataset(f, "distance", distance.astype(np.float64))
        write_dataset(f, "split", table.split.astype(np.int8))
        f.attrs["k"] = np.int64(cfg.k)
        f.attrs["horizon"] = np.float64(common.horizon)
        f.attrs["inertia"] = np.float64(lib.inertia)
        f.attrs["normalisation"] = NORMALISATION
        f.attrs["min_end_distance"] = np.float64(cfg.min_end_distance)
        f.attrs["pieces"] = np.int64(common.pieces)
        f.attrs["lam"] = np.int64(common.lam)
        f.attrs["n_points"] = np.int64(n_points)
        f.attrs["frame"] = "planning"
        f.attrs["trajectories"] = np.int64(len(table))
        f.attrs["train_trajectories"] = np.int64(len(train_rows))
        f.attrs["mean_rms_distance"] = np.float64(distance[train_rows].mean())
        f.attrs["mean_rms_distance_all"] = np.float64(distance.mean() if len(distance) else 0.0)
    return out


def picture(file: Path, info: dict):
    """The library: top and side views, coloured by count."""
    from e2eplan.primitives.plot import save_library_png

    return lambda png: save_library_png(file, png)


PRIMITIVES = Input("--primitives", PRIMITIVES_SCHEMA.name, "Primitive library from build-primitives (schema e2eplan/primitives).",
                   "primitives.h5")
"""The primitives input of the stages after build-primitives."""

STAGE = Stage(
    name="build-primitives",
    help="Cluster the train experts' constraint points (planning frame, end distance normalised) into K primitives.\n\n"
         "One in-process k-means (seconds at the default scale): no --workers or --scheduler.",
    inputs=(EXPERTS,),
    output=Output(PRIMITIVES_SCHEMA.name, "primitives.h5", "Output primitive library (schema e2eplan/primitives)."),
    sections=("common", "build_primitives"),
    main=main,
    picture=Picture(picture, help="Also draw the library (top and side views, coloured by count)."),
)
