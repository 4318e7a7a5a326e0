"""The model artifact (schema ``e2eplan/model``): weights as datasets, everything else as JSON attributes.

Datasets: ``weights/<name>`` one per entry of the network's state dict (float32; the buffer
``primitive_mask`` as bool), where ``primitives`` (K, Nλ, 3) is the library the network was
trained with (planning frame, m). Root attributes: ``mode`` (imitation | joint),
``architecture`` (JSON of :class:`~e2eplan.model.config.Architecture`: layer sizes, output
bounds, K, Nλ, image size, input normalisation), ``history`` (JSON list, one record per epoch:
epoch, lr, train and val metrics; no wall-clock time), ``best_epoch``, ``final`` (JSON: the best
state's validation metrics on all val samples and on those whose primitive the network may
choose), ``k``, ``n_points``, ``kept_primitives``. Reading never unpickles: every weight must be
a plain numeric dataset whose name and shape the architecture expects.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from typing import Any

import h5py
import numpy as np

from e2eplan.artifacts import Schema, open_artifact, register_schema
from e2eplan.errors import ArtifactError

WEIGHTS = "weights"
"""Group holding one dataset per state-dict entry."""
ROOT_ATTRS = ("mode", "architecture", "history", "best_epoch", "final", "k", "n_points", "kept_primitives")
"""Root attributes every model file carries (besides provenance)."""


def _json_attr(f: h5py.File, name: str) -> Any:
    try:
        return json.loads(f.attrs[name])
    except (KeyError, TypeError, ValueError):
        raise ArtifactError(f"{f.filename}: root attribute {name!r} is missing or not JSON") from None


def _validate(f: h5py.File) -> list[str]:
    problems = [f"missing root attribute '{a}'" for a in ROOT_ATTRS if a not in f.attrs]
    if problems:
        return problems
    if WEIGHTS not in f or not isinstance(f[WEIGHTS], h5py.Group):
        return ["missing group /weights"]
    for name, ds in f[WEIGHTS].items():
        if not isinstance(ds, h5py.Dataset) or ds.dtype.kind not in "fb":
            problems.append(f"weights/{name}: not a plain float or bool dataset ({getattr(ds, 'dtype', 'group')})")
        elif ds.dtype.kind == "f" and not np.all(np.isfinite(ds[()])):
            problems.append(f"weights/{name}: non-finite values")
    try:
        from e2eplan.train.checkpoint import expected_shapes

        arch = _json_attr(f, "architecture")
        want = expected_shapes(arch)
        have = {n: tuple(ds.shape) for n, ds in f[WEIGHTS].items()}
        for n in sorted(set(want) | set(have)):
            if want.get(n) != have.get(n):
                problems.append(f"weights/{n}: shape {have.get(n)}, the architecture expects {want.get(n)}")
    except (ArtifactError, KeyError, TypeError, ValueError) as exc:
        problems.append(f"architecture: {exc}")
    return problems


def _summarize(f: h5py.File) -> dict[str, Any]:
    history = json.loads(f.attrs.get("history", "[]"))
    n_params = sum(int(np.prod(ds.shape)) for n, ds in f[WEIGHTS].items() if n not in ("primitives", "primitive_mask")) if WEIGHTS in f else 0
    last = history[-1] if history else {}
    best = int(f.attrs.get("best_epoch", -1))
    best_rec = next((h for h in history if h.get("epoch") == best), {})
    return {
        "mode": str(f.attrs.get("mode", "")),
        "parameters": n_params,
        "k": int(f.attrs.get("k", 0)),
        "kept_primitives": int(f.attrs.get("kept_primitives", 0)),
        "epochs": len(history),
        "best_epoch": best,
        "best_val": best_rec.get("val", {}),
        "last_train": last.get("train", {}),
        "final": json.loads(f.attrs.get("final", "{}")),
        "history": [{"epoch": h["epoch"], "train_loss": h["train"].get("loss"), "val_loss": h["val"].get("loss"),
                     "val_top1": h["val"].get("top1"), "val_safe": h["val"].get("safe"), "val_energy": h["val"].get("energy")} for h in history],
    }


MODEL_SCHEMA = register_schema(Schema(name="e2eplan/model", version=1, validate=_validate, summarize=_summarize))


@dataclass
class ModelFile:
    """A model artifact in memory."""

    arrays: dict[str, np.ndarray]
    """State dict entries (name → array)."""
    architecture: dict
    """Architecture JSON."""
    mode: str
    """Training mode."""
    history: list[dict]
    """Per-epoch records."""
    best_epoch: int
    """Epoch of the kept state."""
    final: dict
    """Final validation metrics of the kept state."""
    content_sha256: str
    """The file's content hash."""
    path: str
    """Where it was read from."""


def read_model_file(path: str | os.PathLike) -> ModelFile:
    """Read a model artifact (schema checked; weights refused unless plain float/bool datasets)."""
    with open_artifact(path, MODEL_SCHEMA) as f:
        missing = [a for a in ROOT_ATTRS if a not in f.attrs]
        if missing:
            raise ArtifactError(f"{path}: missing root attribute '{missing[0]}'")
        if WEIGHTS not in f or not isinstance(f[WEIGHTS], h5py.Group):
            raise ArtifactError(f"{path}: missing group /weights")
        arrays = {}
        for name, ds in f[WEIGHTS].items():
            if not isinstance(ds, h5py.Dataset) or ds.dtype.kind not in "fb":
                raise ArtifactError(f"{path}: weights/{name} is not a plain float or bool dataset (found {getattr(ds, 'dtype', 'a group')}); refusing to load it")
            arrays[name] = ds[()]
        return ModelFile(
            arrays=arrays, architecture=_json_attr(f, "architecture"), mode=str(f.attrs["mode"]),
            history=_json_attr(f, "history"), best_epoch=int(f.attrs["best_epoch"]), final=_json_attr(f, "final"),
            content_sha256=str(f.attrs.get("content_sha256", "")), path=str(path),
        )
