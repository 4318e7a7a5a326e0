"""HDF5 artifacts: schema, version, provenance, atomic write, content hash, validation (DESIGN §10).

Every artifact carries these root attributes:

- ``schema`` (e.g. ``e2eplan/worlds``) and ``schema_version`` (int);
- ``e2eplan_version``;
- ``config`` (JSON of the stage's resolved configuration) and ``config_sha256``;
- ``inputs`` (JSON: for each input artifact its path and ``content_sha256``);
- ``content_sha256``: SHA-256 over every dataset (name, dtype, shape, bytes) and every
  non-provenance attribute, in sorted order — no wall-clock time, so the same inputs give the
  same bytes;
- ``object_sha256`` (JSON): one SHA-256 per dataset (with its attributes) and per group's
  attributes (``"@"`` the root's, ``"name@"`` a group's), so a reader can verify exactly what it
  uses and ``inspect`` can name what changed.

Readers verify what they use (:func:`verify_objects`, or ``open_artifact(..., verify=True)``
for the whole file: dataset shapes and dtypes, the schema's value checks, every object hash) and
refuse a file whose bytes changed, naming the file and the dataset.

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
import tempfile
from collections.abc import Callable, Iterable, Iterator, Mapping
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
    "object_sha256",
)
"""Root attributes that describe the artifact rather than its content (left out of the hashes)."""

_HASH_BLOCK_BYTES = 64 << 20
"""Datasets are hashed in blocks along axis 0 of about this size (the digest is the same)."""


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


# --------------------------------------------------------------------------- writing


def write_dataset(group: h5py.Group, name: str, data: Any, **kwargs: Any) -> h5py.Dataset:
    """Create a dataset without timestamps (byte-identical reruns)."""
    return group.create_dataset(name, data=data, track_times=False, **kwargs)


def input_record(path: str | os.PathLike) -> dict[str, str]:
    """Provenance record of an input artifact: its path and the content hash of its bytes as read
    (recomputed, or taken from the verification a reader in this process ran on the same file;
    never the stored attribute, which a changed file would still carry)."""
    path = Path(path)
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise ArtifactError(f"{path}: cannot read the input for its provenance record ({_h5_reason(exc)})") from None
    with f:
        return {"path": str(path), "content_sha256": verified_content_sha256(f)}


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError, ValueError):
        return True
    return True


def remove_stale_temporaries(path: str | os.PathLike) -> list[Path]:
    """Delete ``.<name>.tmp-<pid>`` files beside ``path`` left by processes that no longer run
    (a stage killed with SIGKILL cannot clean up after itself); returns what was removed."""
    path = Path(path)
    removed = []
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        return removed
    for tmp in parent.glob(f".{path.name}.tmp-*"):
        suffix = tmp.name.rsplit("-", 1)[-1]
        if suffix.isdigit() and int(suffix) != os.getpid() and not _pid_alive(int(suffix)):
            with contextlib.suppress(OSError):
                tmp.unlink()
                removed.append(tmp)
    return removed


def _h5_reason(exc: BaseException) -> str:
    text = str(exc)
    for marker in ("errno = ", "error message = "):
        if marker in text:
            return text.split(marker, 1)[1].split(",")[0].strip(" '")
    return text.split("(")[0].strip() or type(exc).__name__


def check_output(
    path: str | os.PathLike, inputs: Iterable[str | os.PathLike] = (), *, option: str = "--out"
) -> Path:
    """Refuse an output path before any work: an existing directory, one of the inputs, or a
    place where no file can be created (ConfigError, exit 2; the last an
    :class:`~e2eplan.errors.OutputPathError`). Creates missing parent directories, as the writer would."""
    from e2eplan.errors import ConfigError

    path = Path(path)
    if path.is_dir():
        raise ConfigError(f"{option} {path}: is a directory; give a file name")
    target = path.resolve()
    for inp in inputs:
        if inp is None:
            continue
        inp = Path(inp)
        if inp.resolve() == target or (inp.exists() and path.exists() and os.path.samefile(inp, path)):
            raise ConfigError(f"{option} {path}: is also an input; the stage would replace what it reads")
    _probe_writable(path.parent if str(path.parent) else Path("."), path, option)
    return path


def recorded_inputs(path: str | os.PathLike, schema) -> dict:
    """The ``inputs`` root attribute of an artifact (input name → {path, content_sha256}), as
    :func:`write_artifact` records it; ArtifactError naming the file when it is not JSON."""
    with open_artifact(path, schema) as f:
        try:
            return json.loads(f.attrs.get("inputs", "{}"))
        except (TypeError, ValueError):
            raise ArtifactError(f"{path}: root attribute 'inputs' is not valid JSON") from None


def check_output_dir(path: str | os.PathLike, *, option: str = "--out", inputs: Iterable[str | os.PathLike] = (),
                     owned: Iterable[str] | None = None) -> Path:
    """Refuse an output folder before any work, leaving nothing behind (ConfigError, exit 2): an
    existing file; a folder that is or holds one of ``inputs``; with ``owned`` (the names the stage
    writes there) an existing folder holding anything else, since the stage replaces it; a folder
    whose nearest existing ancestor cannot be written (OutputPathError: a folder is made there
    and removed again, so a file system that refuses writes is caught too)."""
    from e2eplan.errors import ConfigError, OutputPathError

    path = Path(path)
    if path.exists() and not path.is_dir():
        raise ConfigError(f"{option} {path}: exists and is not a directory; this stage writes a folder")
    real = Path(os.path.realpath(path))
    for inp in inputs:
        if inp is not None and (real == Path(os.path.realpath(inp)) or real in Path(os.path.realpath(inp)).parents):
            raise ConfigError(f"{option} {path}: holds {inp}, which the stage reads or writes; it replaces this folder, "
                              "so give one that holds none of its files")
    if owned is not None and real.is_dir():
        extra = sorted(e.name for e in real.iterdir() if e.name not in set(owned))
        if extra:
            raise ConfigError(f"{option} {path}: holds {extra[0]!r}, which this stage does not write; it replaces the "
                              "folder, so give a new folder or one it wrote")
    base = path.absolute()
    while not base.exists():
        base = base.parent
    probe = None
    try:
        if base.is_dir():
            probe = Path(tempfile.mkdtemp(prefix=f".{path.name or 'out'}.probe-", dir=base))
    except OSError:
        probe = None
    if probe is None:
        raise OutputPathError(f"{option} {path}: cannot write there ({base} is not a writable directory)")
    probe.rmdir()
    return path


def _probe_writable(directory: Path, shown: Path, option: str) -> None:
    """Make ``directory`` and create and delete a file in it, or ArtifactError naming ``shown``."""
    try:
        directory.mkdir(parents=True, exist_ok=True)
        probe = directory / f".{shown.name}.probe-{os.getpid()}"
        probe.touch()
        probe.unlink()
    except OSError as exc:
        from e2eplan.errors import OutputPathError

        raise OutputPathError(f"{option} {shown}: cannot write there ({exc.strerror or exc})") from None


@contextlib.contextmanager
def write_artifact(
    path: str | os.PathLike,
    schema: Schema,
    *,
    config: Mapping[str, Any],
    inputs: Mapping[str, str | os.PathLike] | None = None,
) -> Iterator[h5py.File]:
    """Open a new artifact for writing; it appears under ``path`` only if the block succeeds.

    Yields an ``h5py.File`` on a temporary file beside ``path`` (``.<name>.tmp-<pid>``; those
    of dead processes are removed first). Use :func:`write_dataset` (or ``track_times=False``)
    for datasets. On success the provenance attributes and the hashes are stored and the file
    is renamed into place; on any exception (SIGINT and SIGTERM included) it is deleted.
    """
    path = Path(path)
    if path.parent and not path.parent.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
    if path.is_dir():
        raise ArtifactError(f"{path}: is a directory; cannot write the artifact there")
    remove_stale_temporaries(path)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    input_records = {k: input_record(v) for k, v in sorted((inputs or {}).items())}
    cfg = config_json(config)
    try:
        try:
            f = h5py.File(tmp, "w", libver=("earliest", "v110"))
        except OSError as exc:
            raise ArtifactError(f"{path}: cannot write ({_h5_reason(exc)})") from None
        with f:
            yield f
            f.attrs["schema"] = schema.name
            f.attrs["schema_version"] = np.int64(schema.version)
            f.attrs["e2eplan_version"] = __version__
            f.attrs["config"] = cfg
            f.attrs["config_sha256"] = hashlib.sha256(cfg.encode()).hexdigest()
            f.attrs["inputs"] = json.dumps(input_records, sort_keys=True)
            content, objects = _hashes(f)
            f.attrs["content_sha256"] = content
            f.attrs["object_sha256"] = json.dumps(objects, sort_keys=True)
        try:
            os.replace(tmp, path)
        except OSError as exc:
            raise ArtifactError(f"{path}: cannot write ({exc.strerror or exc})") from None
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


def _int_attr(value: Any) -> int | None:
    """An integer attribute (``schema_version``), or None when it is not an integer."""
    if isinstance(value, (bool, np.bool_)):
        return None
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)) and float(value).is_integer():
        return int(value)
    return None


def open_artifact(path: str | os.PathLike, schema: Schema | str, *, verify: bool = False) -> h5py.File:
    """Open an artifact read-only after checking its schema name and version.

    Raises ``ArtifactError`` with one line naming the file, the expected and the found schema.
    ``verify=True`` also checks the whole file before returning it: the schema's dataset shapes
    and dtypes, its value checks (NaN, indices out of range, ...) and every stored hash, and
    refuses the first problem by name. The caller closes the returned file (use it as a
    context manager).
    """
    if isinstance(schema, str):
        schema = _REGISTRY[schema]
    path = Path(path)
    f = _open_h5(path)
    try:
        found = f.attrs.get("schema")
        found_version = f.attrs.get("schema_version")
        if found is None:
            raise ArtifactError(f"{path}: not an e2eplan artifact (no 'schema' attribute); expected {schema.name}")
        if isinstance(found, bytes):
            found = found.decode()
        if found != schema.name:
            raise ArtifactError(f"{path}: wrong schema: expected {schema.name}, found {found}")
        if _int_attr(found_version) != schema.version:
            raise ArtifactError(
                f"{path}: unsupported {schema.name} version: expected {schema.version}, found "
                f"{_int_attr(found_version) if _int_attr(found_version) is not None else repr(found_version)}"
            )
        if verify:
            problems = artifact_problems(f, schema, str(path))
            if problems:
                more = f" (+{len(problems) - 1} more)" if len(problems) > 1 else ""
                raise ArtifactError(f"{path}: {problems[0]}{more}")
    except BaseException:
        f.close()
        raise
    return f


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


def artifact_config(f: h5py.File) -> dict[str, Any]:
    """The resolved configuration stored in an artifact (ArtifactError naming the file and the
    attribute when it is missing or not a JSON mapping)."""
    try:
        config = json.loads(f.attrs["config"])
    except (KeyError, TypeError, ValueError):
        raise ArtifactError(f"{f.filename}: root attribute 'config' is missing or not JSON") from None
    if not isinstance(config, dict):
        raise ArtifactError(f"{f.filename}: root attribute 'config' is not a JSON mapping")
    return config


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


def describe_file(path: str | os.PathLike) -> dict[str, Any]:
    """Everything ``inspect --json`` prints: provenance, datasets, summary, validity, problems.

    Never raises for a readable HDF5 file: a wrong attribute type, a corrupted chunk or a
    failing check becomes a problem in the list (``valid`` False).
    """
    path = Path(path)
    with _open_h5(path) as f:
        problems: list[str] = []
        attrs = {k: f.attrs.get(k) for k in PROVENANCE_ATTRS}
        name = attrs["schema"]
        name = name.decode() if isinstance(name, bytes) else name
        if name is not None and not isinstance(name, str):
            problems.append(f"root attribute 'schema' is not a string: {name!r}")
            name = str(name)
        version = _int_attr(attrs["schema_version"])
        out: dict[str, Any] = {
            "path": str(path),
            "schema": name,
            "schema_version": version if version is not None or attrs["schema_version"] is None else str(attrs["schema_version"]),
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
            if version is None:
                problems.append(f"schema_version {attrs['schema_version']!r} is not an integer")
            elif version != schema.version:
                problems.append(f"schema version {version}, this e2eplan reads {schema.version}")
        if schema is None:
            problems += config_problems(f)
        if schema is not None:
            problems += artifact_problems(f, schema, str(path))
        else:
            try:
                problems += hash_problems(f, str(path))
            except ArtifactError as exc:
                problems.append(str(exc).split(": ", 1)[-1])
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
