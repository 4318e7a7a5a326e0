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

The ideas live in their own modules, re-exported here for the stages: :mod:`e2eplan.hashing`
(content and object hashes, :func:`verify_objects`), :mod:`e2eplan.schemas` (``Schema``,
``DatasetSpec``, the registry, validation) and :mod:`e2eplan.outputs` (output paths checked before
any work). This module writes and reads: :func:`write_artifact`, :func:`open_artifact`, the
provenance records (:func:`input_record`, :func:`recorded_inputs`), the checks that inputs belong
together (:func:`require_attr_match`, :func:`require_built_from`) and :func:`describe_file`.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from e2eplan import __version__
from e2eplan.errors import ArtifactError
from e2eplan.hashing import (PROVENANCE_ATTRS, _h5_reason, _hashes, array_sha256, config_json,  # noqa: F401  (re-exported)
                             content_sha256, hash_problems, object_sha256, verified_content_sha256, verify_objects)
from e2eplan.outputs import _pid_alive, check_output, check_output_dir, remove_stale_temporaries  # noqa: F401  (re-exported)
from e2eplan.schemas import (_REGISTRY, DatasetSpec, Schema, _int_attr, artifact_problems,  # noqa: F401  (re-exported)
                             config_problems, dataset_problems, register_schema, registered_schemas)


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


def recorded_inputs(path: str | os.PathLike, schema) -> dict:
    """The ``inputs`` root attribute of an artifact (input name → {path, content_sha256}), as
    :func:`write_artifact` records it; ArtifactError naming the file when it is not JSON."""
    with open_artifact(path, schema) as f:
        try:
            return json.loads(f.attrs.get("inputs", "{}"))
        except (TypeError, ValueError):
            raise ArtifactError(f"{path}: root attribute 'inputs' is not valid JSON") from None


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


def stored_content_hash(path: str | os.PathLike, schema: Schema | str) -> str:
    """The ``content_sha256`` an artifact of ``schema`` carries (its schema checked first)."""
    with open_artifact(path, schema) as f:
        return str(f.attrs.get("content_sha256", ""))


def require_built_from(path: str | os.PathLike, schema: Schema | str, key: str, upstream: str | os.PathLike,
                       upstream_schema: Schema | str, verb: str, *, required: bool = True, named_by: str | None = None) -> None:
    """Refuse ``path`` unless its recorded input ``key`` is ``upstream`` (the same content hash).

    ``verb`` says how ``path`` was made from it ("recorded from", "built from", "trained with"):
    ``path: built from another experts file (P, content_sha256 …), not UPSTREAM (…)``. A file that
    records no ``key`` input is refused when ``required``, else passes. With ``named_by`` (the
    kind of ``path``, e.g. "dataset") the error names ``upstream`` as the file that does not belong:
    ``UPSTREAM: not the worlds the dataset PATH was rendered from (…)``."""
    have = stored_content_hash(upstream, upstream_schema)
    rec = recorded_inputs(path, schema).get(key) or {}
    want = rec.get("content_sha256")
    if not want:
        if required:
            raise ArtifactError(f"{path}: records no {key} input; cannot tell whether it was {verb} {upstream}")
        return
    if want == have:
        return
    if named_by is not None:
        raise ArtifactError(f"{upstream}: not the {key} the {named_by} {path} was {verb} (content hash {have[:12]}…, "
                            f"{named_by} names {want[:12]}…)")
    raise ArtifactError(f"{path}: {verb} another {key} file ({rec.get('path', '?')}, content_sha256 {want[:12]}), "
                        f"not {upstream} ({have[:12]})")


def require_same_library(path: str | os.PathLike, what: str, primitives: np.ndarray, library: str | os.PathLike,
                         library_primitives: np.ndarray) -> None:
    """Refuse a model (``path``, described as ``what``) whose primitives (K, Nλ, 3) are not the
    library's: K and Nλ by name, then the values (to 1e-5 m)."""
    primitives, library_primitives = np.asarray(primitives), np.asarray(library_primitives)
    require_attr_match(path, f"K of {what} against the library's", int(library_primitives.shape[0]), int(primitives.shape[0]))
    require_attr_match(path, f"Nλ of {what} against the library's", int(library_primitives.shape[1]), int(primitives.shape[1]))
    if primitives.shape != library_primitives.shape or not np.allclose(primitives, library_primitives, atol=1e-5):
        raise ArtifactError(f"{path}: {what} was trained with another primitive library than {library}")
