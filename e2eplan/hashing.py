"""Content and object hashes of HDF5 artifacts, and the check of what a reader uses (DESIGN §10).

``content_sha256``: SHA-256 over every dataset (name, dtype, shape, bytes) and every
non-provenance attribute, in sorted order (no wall-clock time, so the same inputs give the same
bytes). ``object_sha256``: one SHA-256 per dataset (with its attributes) and per group's
attributes (``"@"`` the root's, ``"name@"`` a group's), so a reader can verify exactly what it
uses (:func:`verify_objects`) and ``inspect`` can name what changed (:func:`hash_problems`).
Datasets are hashed in blocks of about 64 MiB along axis 0: one pass, bounded memory.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Iterable, Iterator, Mapping
from typing import Any

import h5py
import numpy as np

from e2eplan.errors import ArtifactError

PROVENANCE_ATTRS = (
    "schema",
    "schema_version",
    "e2eplan_version",
    "config",
    "config_sha256",
    "inputs",
    "content_sha256",
    "object_sha256",
)
"""Root attributes that describe the artifact rather than its content (left out of the hashes)."""

_HASH_BLOCK_BYTES = 64 << 20
"""Datasets are hashed in blocks along axis 0 of about this size (the digest is the same)."""


def _h5_reason(exc: BaseException) -> str:
    text = str(exc)
    for marker in ("errno = ", "error message = "):
        if marker in text:
            return text.split(marker, 1)[1].split(",")[0].strip(" '")
    return text.split("(")[0].strip() or type(exc).__name__


def _attr_repr(value: Any) -> bytes:
    if isinstance(value, bytes):
        return value
    if isinstance(value, str):
        return value.encode()
    arr = np.asarray(value)
    if arr.dtype.kind in "OUS":
        return repr(arr.tolist()).encode()
    return arr.dtype.str.encode() + repr(arr.shape).encode() + np.ascontiguousarray(arr).tobytes()


def _dataset_blocks(ds: h5py.Dataset, where: str = "") -> Iterator[np.ndarray]:
    """A dataset's values in C order, in blocks along axis 0 (object dtype: one block)."""
    try:
        if ds.dtype.kind == "O" or ds.ndim == 0 or ds.shape[0] == 0:
            yield np.asarray(ds[()])
            return
        row = max(1, int(np.prod(ds.shape[1:], dtype=np.int64)) * ds.dtype.itemsize)
        step = max(1, _HASH_BLOCK_BYTES // row)
        if ds.chunks is not None:
            step = max(ds.chunks[0], step // ds.chunks[0] * ds.chunks[0])
        for start in range(0, ds.shape[0], step):
            yield ds[start : start + step]
    except OSError as exc:  # a corrupted compressed chunk
        raise ArtifactError(f"{where or ds.file.filename}: dataset {ds.name.lstrip('/')} is unreadable "
                            f"({_h5_reason(exc)}); corrupt file?") from None


def _update_with_values(hashes: list, dtype: np.dtype, shape: tuple, blocks: Iterable[np.ndarray]) -> None:
    head = np.dtype(dtype).str.encode() + repr(tuple(shape)).encode()
    for h in hashes:
        h.update(head)
    for block in blocks:
        arr = np.asarray(block)
        data = repr(arr.tolist()).encode() if arr.dtype.kind == "O" else np.ascontiguousarray(arr).tobytes()
        for h in hashes:
            h.update(data)


def _attrs_bytes(obj: h5py.HLObject, skip: tuple[str, ...] = ()) -> bytes:
    parts = []
    for key in sorted(obj.attrs.keys()):
        if key in skip:
            continue
        parts.append(b"@" + key.encode() + b"=" + _attr_repr(obj.attrs[key]))
    return b"".join(parts)


def array_sha256(data: np.ndarray, attrs: Mapping[str, Any] | None = None) -> str:
    """The object hash of one dataset from its values in memory (as :func:`object_sha256` stores it)."""
    h = hashlib.sha256()
    arr = np.asarray(data)
    _update_with_values([h], arr.dtype, arr.shape, [arr])
    for key in sorted(attrs or {}):
        h.update(b"@" + key.encode() + b"=" + _attr_repr(attrs[key]))
    return h.hexdigest()


def _hashes(f: h5py.File, where: str = "") -> tuple[str, dict[str, str]]:
    """(content_sha256, object hashes) in one pass over the file."""
    whole = hashlib.sha256()
    objects: dict[str, str] = {}
    root = _attrs_bytes(f, PROVENANCE_ATTRS)
    whole.update(root)
    objects["@"] = hashlib.sha256(root).hexdigest()
    names: list[str] = []
    f.visit(names.append)
    for name in sorted(names):
        obj = f[name]
        whole.update(b"\0" + name.encode())
        attrs = _attrs_bytes(obj)
        if isinstance(obj, h5py.Dataset):
            one = hashlib.sha256()
            _update_with_values([whole, one], obj.dtype, obj.shape, _dataset_blocks(obj, where))
            one.update(attrs)
            objects[name] = one.hexdigest()
        else:
            objects[name + "@"] = hashlib.sha256(attrs).hexdigest()
        whole.update(attrs)
    return whole.hexdigest(), objects


def content_sha256(f: h5py.File) -> str:
    """SHA-256 over every dataset and every non-provenance attribute, in sorted order."""
    return _hashes(f)[0]


_RECOMPUTED: dict[tuple, str] = {}
"""File identity (real path, device, inode, size, mtime) → the content hash recomputed from its
bytes by a verifying reader in this process (what :func:`input_record` records)."""


def _identity(path: str | os.PathLike) -> tuple | None:
    try:
        st = os.stat(path)
    except OSError:
        return None
    return (os.path.realpath(path), st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns)


def verified_content_sha256(f: h5py.File) -> str:
    """The content hash recomputed from the bytes of the open file ``f`` (from the verification a
    reader just ran when there was one, else computed now)."""
    key = _identity(f.filename)
    if key is not None and key in _RECOMPUTED:
        return _RECOMPUTED[key]
    content = _hashes(f, f.filename)[0]
    if key is not None:
        _RECOMPUTED[key] = content
    return content


def object_sha256(f: h5py.File) -> dict[str, str]:
    """One SHA-256 per dataset (values, dtype, shape, attributes) and per group's attributes."""
    return _hashes(f)[1]


def _stored_objects(f: h5py.File) -> dict[str, str] | None:
    raw = f.attrs.get("object_sha256")
    if raw is None:
        return None
    try:
        return dict(json.loads(raw))
    except (TypeError, ValueError):
        return {}


def _describe_object(name: str) -> str:
    if name == "@":
        return "the root attributes"
    if name.endswith("@"):
        return f"the attributes of group {name[:-1]}"
    return f"dataset {name}"


def hash_problems(f: h5py.File, where: str = "") -> list[str]:
    """What changed since the file was written: each dataset or attribute set whose hash differs."""
    stored_content = f.attrs.get("content_sha256")
    content, objects = _hashes(f, where)
    key = _identity(f.filename)
    if key is not None:
        _RECOMPUTED[key] = content
    problems: list[str] = []
    stored = _stored_objects(f)
    if stored:
        for name in sorted(set(stored) | set(objects)):
            if name not in objects:
                problems.append(f"{_describe_object(name)} was removed (bytes changed since written)")
            elif name not in stored:
                problems.append(f"{_describe_object(name)} was added (bytes changed since written)")
            elif stored[name] != objects[name]:
                problems.append(f"{_describe_object(name)} changed since written ({'their' if name.endswith('@') else 'its'} SHA-256 differs)")
    if stored_content != content:
        problems.append(f"content_sha256 mismatch: stored {stored_content}, recomputed {content}")
    return problems


def verify_objects(f: h5py.File, path: str | os.PathLike, arrays: Mapping[str, np.ndarray]) -> None:
    """Refuse (ArtifactError naming the file and the dataset) arrays read from ``f`` whose hash
    differs from the one stored when the file was written. Files without ``object_sha256``
    (written before it existed) are checked against ``content_sha256`` instead."""
    stored = _stored_objects(f)
    if stored is None:
        problems = hash_problems(f, str(path))
        if problems:
            raise ArtifactError(f"{path}: {problems[0]}")
        return
    for name, data in arrays.items():
        key = name.lstrip("/")
        if key not in stored:
            raise ArtifactError(f"{path}: dataset {key} has no stored hash; the file was changed since written")
        if array_sha256(data, dict(f[key].attrs)) != stored[key]:
            raise ArtifactError(f"{path}: dataset {key} changed since written (its SHA-256 differs); refusing it")
    root = hashlib.sha256(_attrs_bytes(f, PROVENANCE_ATTRS)).hexdigest()
    if stored.get("@") != root:
        raise ArtifactError(f"{path}: the root attributes changed since written (their SHA-256 differs); refusing it")


def config_json(config: Mapping[str, Any]) -> str:
    """Canonical JSON of a resolved configuration (sorted keys, no spaces)."""
    return json.dumps(config, sort_keys=True, separators=(",", ":"))

