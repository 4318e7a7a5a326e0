"""HDF5 artifacts: schema, version, provenance, atomic write, content hash, validation (DESIGN §10).

Every artifact carries these root attributes:

- ``schema`` (e.g. ``e2eplan/worlds``) and ``schema_version`` (int);
- ``e2eplan_version``;
- ``config`` (JSON of the stage's resolved configuration) and ``config_sha256``;
- ``inputs`` (JSON: for each input artifact its path and ``content_sha256``);
- ``content_sha256``: SHA-256 over every dataset (name, dtype, shape, bytes) and every
  non-provenance attribute, in sorted order — no wall-clock time, so the same inputs give the
  same bytes.

Writers write to a hidden temporary file beside the target and rename it into place only when
the ``with`` block finishes without an exception, so an interrupted stage never leaves a half
artifact under the final name. Readers check the schema name and version and refuse a mismatch
with one line naming the file, what was expected and what was found.

Each stage registers its schema once with :func:`register_schema`; ``e2eplan inspect`` uses the
registry to validate any artifact the project writes.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from e2eplan import __version__
from e2eplan.errors import ArtifactError

PROVENANCE_ATTRS = (
    "schema",
    "schema_version",
    "e2eplan_version",
    "config",
    "config_sha256",
    "inputs",
    "content_sha256",
)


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


# --------------------------------------------------------------------------- hashing


def _attr_repr(value: Any) -> bytes:
    if isinstance(value, bytes):
        return value
    if isinstance(value, str):
        return value.encode()
    arr = np.asarray(value)
    if arr.dtype.kind in "OUS":
        return repr(arr.tolist()).encode()
    return arr.dtype.str.encode() + repr(arr.shape).encode() + np.ascontiguousarray(arr).tobytes()


def content_sha256(f: h5py.File) -> str:
    """SHA-256 over every dataset and every non-provenance attribute, in sorted order."""
    h = hashlib.sha256()

    def add_attrs(obj: h5py.HLObject, skip: tuple[str, ...] = ()) -> None:
        for key in sorted(obj.attrs.keys()):
            if key in skip:
                continue
            h.update(b"@" + key.encode() + b"=")
            h.update(_attr_repr(obj.attrs[key]))

    add_attrs(f, PROVENANCE_ATTRS)
    names: list[str] = []
    f.visit(names.append)
    for name in sorted(names):
        obj = f[name]
        h.update(b"\0" + name.encode())
        if isinstance(obj, h5py.Dataset):
            data = obj[()]
            arr = np.asarray(data)
            h.update(arr.dtype.str.encode() + repr(arr.shape).encode())
            if arr.dtype.kind == "O":
                h.update(repr(arr.tolist()).encode())
            else:
                h.update(np.ascontiguousarray(arr).tobytes())
        add_attrs(obj)
    return h.hexdigest()


def config_json(config: Mapping[str, Any]) -> str:
    """Canonical JSON of a resolved configuration (sorted keys, no spaces)."""
    return json.dumps(config, sort_keys=True, separators=(",", ":"))


# --------------------------------------------------------------------------- writing


def write_dataset(group: h5py.Group, name: str, data: Any, **kwargs: Any) -> h5py.Dataset:
    """Create a dataset without timestamps (byte-identical reruns)."""
    return group.create_dataset(name, data=data, track_times=False, **kwargs)


def input_record(path: str | os.PathLike) -> dict[str, str]:
    """Provenance record of an input artifact: its path and its stored content hash."""
    path = Path(path)
    with h5py.File(path, "r") as f:
        return {"path": str(path), "content_sha256": str(f.attrs.get("content_sha256", ""))}


@contextlib.contextmanager
def write_artifact(
    path: str | os.PathLike,
    schema: Schema,
    *,
    config: Mapping[str, Any],
    inputs: Mapping[str, str | os.PathLike] | None = None,
) -> Iterator[h5py.File]:
    """Open a new artifact for writing; it appears under ``path`` only if the block succeeds.

    Yields an ``h5py.File`` on a temporary file beside ``path``. Use :func:`write_dataset` (or
    ``track_times=False``) for datasets. On success the provenance attributes and the content
    hash are stored and the file is renamed into place; on any exception it is deleted.
    """
    path = Path(path)
    if path.parent and not path.parent.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    input_records = {k: input_record(v) for k, v in sorted((inputs or {}).items())}
    cfg = config_json(config)
    try:
        with h5py.File(tmp, "w", libver=("earliest", "v110")) as f:
            yield f
            f.attrs["schema"] = schema.name
            f.attrs["schema_version"] = np.int64(schema.version)
            f.attrs["e2eplan_version"] = __version__
            f.attrs["config"] = cfg
            f.attrs["config_sha256"] = hashlib.sha256(cfg.encode()).hexdigest()
            f.attrs["inputs"] = json.dumps(input_records, sort_keys=True)
            f.attrs["content_sha256"] = content_sha256(f)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise


# --------------------------------------------------------------------------- reading


def _open_h5(path: Path) -> h5py.File:
    if not path.exists():
        raise ArtifactError(f"{path}: no such file")
    if path.is_dir():
        raise ArtifactError(f"{path}: is a directory, expected an HDF5 artifact")
    try:
        return h5py.File(path, "r")
    except OSError as exc:
        reason = str(exc).split("(")[0].strip() or "unreadable"
        raise ArtifactError(f"{path}: not a readable HDF5 file ({reason}); truncated or corrupt?") from None


def open_artifact(path: str | os.PathLike, schema: Schema | str) -> h5py.File:
    """Open an artifact read-only after checking its schema name and version.

    Raises ``ArtifactError`` with one line naming the file, the expected and the found schema.
    The caller closes the returned file (use it as a context manager).
    """
    if isinstance(schema, str):
        schema = _REGISTRY[schema]
    path = Path(path)
    f = _open_h5(path)
    found = f.attrs.get("schema")
    found_version = f.attrs.get("schema_version")
    if found is None:
        f.close()
        raise ArtifactError(f"{path}: not an e2eplan artifact (no 'schema' attribute); expected {schema.name}")
    if isinstance(found, bytes):
        found = found.decode()
    if found != schema.name:
        f.close()
        raise ArtifactError(f"{path}: wrong schema: expected {schema.name}, found {found}")
    if found_version is None or int(found_version) != schema.version:
        f.close()
        raise ArtifactError(
            f"{path}: unsupported {schema.name} version: expected {schema.version}, found {found_version}"
        )
    return f


def artifact_config(f: h5py.File) -> dict[str, Any]:
    """The resolved configuration stored in an artifact."""
    return json.loads(f.attrs["config"])


def _check_datasets(f: h5py.File, schema: Schema) -> list[str]:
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


def describe_file(path: str | os.PathLike) -> dict[str, Any]:
    """Everything ``inspect --json`` prints: provenance, datasets, summary, validity, problems."""
    path = Path(path)
    with _open_h5(path) as f:
        problems: list[str] = []
        attrs = {k: f.attrs.get(k) for k in PROVENANCE_ATTRS}
        name = attrs["schema"]
        name = name.decode() if isinstance(name, bytes) else name
        out: dict[str, Any] = {
            "path": str(path),
            "schema": name,
            "schema_version": None if attrs["schema_version"] is None else int(attrs["schema_version"]),
            "e2eplan_version": attrs["e2eplan_version"],
        }
        for key in ("config", "inputs"):
            try:
                out[key] = json.loads(attrs[key]) if attrs[key] is not None else None
            except (TypeError, ValueError):
                out[key] = None
                problems.append(f"root attribute '{key}' is not valid JSON")
            if attrs[key] is None:
                problems.append(f"missing root attribute '{key}'")
        out["content_sha256"] = attrs["content_sha256"]
        datasets: dict[str, Any] = {}

        def visit(n: str, obj: Any) -> None:
            if isinstance(obj, h5py.Dataset):
                datasets[n] = {"shape": list(obj.shape), "dtype": str(obj.dtype)}

        f.visititems(visit)
        out["datasets"] = dict(sorted(datasets.items()))
        schema = _REGISTRY.get(name) if name else None
        if name is None:
            problems.insert(0, "not an e2eplan artifact (no 'schema' attribute)")
        elif schema is None:
            problems.insert(0, f"unknown schema {name}")
        else:
            if out["schema_version"] != schema.version:
                problems.append(f"schema version {out['schema_version']}, this e2eplan reads {schema.version}")
            problems += _check_datasets(f, schema)
            if not problems and schema.validate is not None:
                problems += schema.validate(f)
        if attrs["config"] is not None:
            cfg_hash = hashlib.sha256(str(attrs["config"]).encode()).hexdigest()
            if attrs["config_sha256"] != cfg_hash:
                problems.append("config_sha256 does not match the stored config")
        actual = content_sha256(f)
        if attrs["content_sha256"] != actual:
            problems.append(f"content_sha256 mismatch: stored {attrs['content_sha256']}, recomputed {actual}")
        summary: dict[str, Any] = {}
        if schema is not None and schema.summarize is not None and not problems:
            try:
                summary = schema.summarize(f)
            except Exception as exc:  # a summary must never hide the validation result
                problems.append(f"summary failed: {exc}")
        out["summary"] = summary
        out["valid"] = not problems
        out["problems"] = problems
        return out


def require_attr_match(path: str | os.PathLike, what: str, expected: Any, found: Any) -> None:
    """Refuse inputs built with incompatible settings, naming the setting (DESIGN §11)."""
    if np.ndim(expected) or np.ndim(found):
        same = np.shape(expected) == np.shape(found) and np.allclose(expected, found)
    elif isinstance(expected, float) or isinstance(found, float):
        same = bool(np.isclose(float(expected), float(found)))
    else:
        same = expected == found
    if not same:
        raise ArtifactError(f"{path}: incompatible {what}: expected {expected}, found {found}")
