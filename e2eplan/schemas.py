"""Artifact schemas: what a file of each kind must hold, the registry, and the validation of a file.

Each stage registers its schema once with :func:`register_schema`; ``e2eplan inspect`` uses the
registry to validate any artifact the project writes (:func:`artifact_problems`: dataset shapes
and dtypes, the schema's value checks, the stored configuration, every hash).
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import h5py
import numpy as np

from e2eplan.errors import ArtifactError
from e2eplan.hashing import _h5_reason, hash_problems


@dataclass(frozen=True)
class DatasetSpec:
    """What a schema expects of one dataset: its dtype kind and its shape.

    ``shape`` entries are ints (exact), ``None`` (any) or a string naming a dimension that must
    agree across datasets of the same file (e.g. ``"M"``).
    """

    kind: str
    """numpy dtype kind(s) accepted: 'f' float, 'i' signed int, 'u' unsigned, 'b' bool; e.g. 'iu'."""
    shape: tuple[int | str | None, ...]
    """Expected shape, one entry per axis."""


@dataclass(frozen=True)
class Schema:
    """A registered artifact schema."""

    name: str
    """Schema name, e.g. ``e2eplan/worlds``."""
    version: int
    """Schema version; readers refuse any other."""
    datasets: Mapping[str, DatasetSpec] = field(default_factory=dict)
    """Fixed dataset paths and what they must look like (checked by :func:`validate_file`)."""
    validate: Callable[[h5py.File], list[str]] | None = None
    """Extra checks; returns a list of problems (empty when valid)."""
    summarize: Callable[[h5py.File], dict] | None = None
    """A small JSON-able summary for ``inspect``."""


_REGISTRY: dict[str, Schema] = {}


def register_schema(schema: Schema) -> Schema:
    """Register a schema by name (idempotent for the same object) and return it."""
    _REGISTRY[schema.name] = schema
    return schema


def registered_schemas() -> dict[str, Schema]:
    """Name → schema of every registered schema."""
    return dict(_REGISTRY)


def _int_attr(value: Any) -> int | None:
    """An integer attribute (``schema_version``), or None when it is not an integer."""
    if isinstance(value, (bool, np.bool_)):
        return None
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)) and float(value).is_integer():
        return int(value)
    return None


def artifact_problems(f: h5py.File, schema: Schema, where: str = "") -> list[str]:
    """Everything wrong with an open artifact of ``schema``: dataset shapes and dtypes, the
    schema's value checks, then the hashes (which name each dataset whose bytes changed)."""
    problems = dataset_problems(f, schema) + config_problems(f)
    unreadable: OSError | None = None
    if not problems and schema.validate is not None:
        try:
            problems += schema.validate(f)
        except ArtifactError as exc:
            problems.append(str(exc).split(": ", 1)[-1])
        except OSError as exc:  # a corrupted chunk: the hash pass below names the dataset
            unreadable = exc
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            problems.append(f"malformed content ({type(exc).__name__}: {' '.join(str(exc).split())})")
    try:
        problems += hash_problems(f, where)
    except ArtifactError as exc:
        problems.insert(0, str(exc).split(": ", 1)[-1])
    else:
        if unreadable is not None:
            problems.insert(0, f"unreadable data ({_h5_reason(unreadable)}); corrupt file?")
    return problems


def config_problems(f: h5py.File) -> list[str]:
    """The stored ``config`` against its ``config_sha256`` (the content hash leaves provenance out,
    so this is what covers the configuration a reader takes settings from)."""
    raw = f.attrs.get("config")
    if raw is None:
        return []
    text = raw.decode(errors="replace") if isinstance(raw, bytes) else str(raw)
    if f.attrs.get("config_sha256") != hashlib.sha256(text.encode()).hexdigest():
        return ["root attribute 'config' changed since written (config_sha256 does not match it)"]
    return []


def dataset_problems(f: h5py.File, schema: Schema) -> list[str]:
    """Missing datasets and wrong dtype kinds or shapes against the schema's dataset specs."""
    problems: list[str] = []
    dims: dict[str, tuple[int, str]] = {}
    for name, spec in schema.datasets.items():
        if name not in f:
            problems.append(f"missing dataset {name}")
            continue
        ds = f[name]
        if not isinstance(ds, h5py.Dataset):
            problems.append(f"{name} is not a dataset")
            continue
        if ds.dtype.kind not in spec.kind:
            problems.append(f"{name}: dtype {ds.dtype} not of kind '{spec.kind}'")
        if len(ds.shape) != len(spec.shape):
            problems.append(f"{name}: shape {ds.shape}, expected {len(spec.shape)} axes")
            continue
        for axis, (want, got) in enumerate(zip(spec.shape, ds.shape)):
            if isinstance(want, int) and want != got:
                problems.append(f"{name}: axis {axis} has {got}, expected {want}")
            elif isinstance(want, str):
                if want in dims and dims[want][0] != got:
                    problems.append(f"{name}: axis {axis} has {got}, but {dims[want][1]} has {want}={dims[want][0]}")
                dims.setdefault(want, (got, name))
    return problems

