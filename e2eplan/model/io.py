"""The model file (schema ``e2eplan/model``): its one writer and its one reader, beside the model.

Datasets: ``weights/<name>`` one per entry of the network's state dict (float32; the buffer
``primitive_mask`` bool), where ``primitives`` (K, Nλ, 3) is the library the network was trained
with (planning frame, m). Root attributes: ``mode`` (imitation | joint), ``architecture`` (JSON of
:class:`~e2eplan.model.config.Architecture`), ``history`` (JSON list, one record per epoch: epoch,
lr, train and val metrics; no wall-clock time), ``best_epoch``, ``final`` (JSON: the kept state's
validation metrics), ``k``, ``n_points``, ``kept_primitives``; the provenance ``config`` holds the
``common`` section the model was trained with (pieces, λ, limits, ρ, horizon, camera).

Order of calls: :func:`write_model` (the train stage) / :func:`read_model_file` (schema, every
hash, the config's own hash, each weight's name, shape, dtype, finiteness and magnitude — the
checks ``inspect`` runs — then the arrays; never unpickles) → :func:`load_network` (a network in
eval mode) → :func:`load_trained` (also the ``common`` config it was trained with) →
:func:`check_settings` (refuse a run's settings that contradict the model, by key; in
:mod:`e2eplan.model.settings_check`, re-exported here). Every reader
of a model (fly, bench, ``train --init``, ``LearnedPlanner.from_files``, the sim) goes through
:func:`read_model_file`; :attr:`ModelFile.content_sha256` is the hash recomputed from what was read.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from dataclasses import dataclass
from functools import lru_cache
from typing import Any, Mapping

import h5py
import numpy as np

from e2eplan.artifacts import Schema, open_artifact, register_schema, verified_content_sha256, write_artifact, write_dataset
from e2eplan.errors import ArtifactError, ConfigError
from e2eplan.model.config import Architecture, InputNorm
from e2eplan.model.settings_check import SETTINGS_KEYS, check_settings  # noqa: F401 (re-exported: the public names stay here)

WEIGHTS = "weights"
"""Group holding one dataset per state-dict entry."""
ROOT_ATTRS = ("mode", "architecture", "history", "best_epoch", "final", "k", "n_points", "kept_primitives")
"""Root attributes every model file carries (besides provenance)."""
MODES = ("imitation", "joint")
"""Training modes a model file may name."""
MAX_ABS_WEIGHT = 1.0e6
"""Largest |value| accepted in a weight: trained weights and the library (metres within the
horizon) are orders of magnitude below it; beyond it the float32 forward pass overflows."""


# --------------------------------------------------------------------------- the network's layout


def state_arrays(net) -> dict[str, np.ndarray]:
    """The network's state dict as numpy arrays (float32; the mask as bool)."""
    out = {}
    for name, t in net.state_dict().items():
        a = t.detach().cpu().numpy()
        out[name] = a.astype(bool) if a.dtype == bool else a.astype(np.float32)
    return out


@lru_cache(maxsize=16)
def _layout(arch_json: str) -> dict[str, tuple[tuple[int, ...], np.dtype]]:
    import torch

    from e2eplan.model.encoder import Encoder
    from e2eplan.model.heads import CorridorHead, PrimitiveHead

    arch = Architecture.from_dict(json.loads(arch_json))
    with torch.device("meta"):  # shapes only: no memory, whatever sizes the file claims
        parts = {"encoder": Encoder(arch), "primitive_head": PrimitiveHead(arch), "corridor_head": CorridorHead(arch)}
    out = {f"{p}.{n}": (tuple(t.shape), np.dtype(np.float32)) for p, m in parts.items() for n, t in m.state_dict().items()}
    out["primitives"] = ((arch.k, arch.n_points, 3), np.dtype(np.float32))
    out["primitive_mask"] = ((arch.k,), np.dtype(bool))
    return out


def expected_layout(arch: dict | Architecture) -> dict[str, tuple[tuple[int, ...], np.dtype]]:
    """State-dict name → (shape, dtype) of the network an architecture describes (the
    :class:`~e2eplan.model.network.PlannerNet` entries: its encoder and heads, then the library)."""
    d = arch.to_dict() if isinstance(arch, Architecture) else arch
    return _layout(json.dumps(d, sort_keys=True))


def expected_shapes(arch: dict | Architecture) -> dict[str, tuple[int, ...]]:
    """State-dict name → shape of the network an architecture describes."""
    return {n: s for n, (s, _) in expected_layout(arch).items()}


def _check_ranges(obj: Any, prefix: str) -> None:
    for f in dataclasses.fields(obj):
        v, m = getattr(obj, f.name), f.metadata
        for name, ok in (("ge", lambda a, b: a >= b), ("gt", lambda a, b: a > b), ("le", lambda a, b: a <= b), ("lt", lambda a, b: a < b)):
            if name in m and not ok(v, m[name]):
                raise ValueError(f"{prefix}{f.name} = {v!r} is out of range")


def parse_architecture(d: Any) -> Architecture:
    """The architecture JSON → :class:`Architecture`, ranges checked (ValueError naming the entry)."""
    if not isinstance(d, dict):
        raise ValueError(f"expected a mapping, found {type(d).__name__}")
    try:
        arch = Architecture.from_dict(d)
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"not an architecture ({type(exc).__name__}: {exc})") from None
    _check_ranges(arch.network, "network.")
    arch.network.validate()
    if not all(0 < c <= 4096 for c in arch.network.channels) or len(arch.network.channels) > 8:
        raise ValueError(f"network.channels {list(arch.network.channels)} out of range")
    for name in ("k", "n_points", "height", "width"):
        if not 0 < getattr(arch, name) <= 4096:
            raise ValueError(f"{name} = {getattr(arch, name)} is out of range")
    for f in dataclasses.fields(InputNorm):
        v = getattr(arch.norm, f.name)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
            raise ValueError(f"norm.{f.name} = {v!r} is not a positive number")
    return arch


# --------------------------------------------------------------------------- validation (inspect and the reader)


def _int(value: Any) -> int | None:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        return None
    return int(value)


def _json(f: h5py.File, name: str) -> Any:
    raw = f.attrs[name]
    try:
        return json.loads(raw.decode() if isinstance(raw, bytes) else raw)
    except (TypeError, ValueError, UnicodeDecodeError):
        raise ValueError(f"root attribute {name!r} is not JSON") from None


def _weight_problems(f: h5py.File, layout: Mapping[str, tuple[tuple[int, ...], np.dtype]] | None) -> list[str]:
    problems = []
    g = f[WEIGHTS]
    names = sorted(g.keys())
    for name in names:
        ds = g[name]
        if not isinstance(ds, h5py.Dataset):
            problems.append(f"weights/{name} is a {type(ds).__name__.lower()}, not a dataset")
            continue
        if ds.dtype.kind not in "fb":
            problems.append(f"weights/{name}: not a plain float or bool dataset (found dtype {ds.dtype}); refusing to load it")
            continue
        want = None if layout is None else layout.get(name)
        if layout is not None and want is None:
            problems.append(f"weights/{name}: not an entry of the architecture's network")
            continue
        if want is not None and tuple(ds.shape) != want[0]:
            problems.append(f"weights/{name}: shape {tuple(ds.shape)}, the architecture expects {want[0]}")
            continue
        dtype = want[1] if want is not None else (np.dtype(bool) if ds.dtype.kind == "b" else np.dtype(np.float32))
        if ds.dtype != dtype:
            problems.append(f"weights/{name}: dtype {ds.dtype}, written as {dtype}")
            continue
        if dtype.kind == "f":
            a = ds[()]
            if not np.all(np.isfinite(a)):
                problems.append(f"weights/{name}: non-finite values ({int(np.sum(~np.isfinite(a)))} of {a.size})")
            elif a.size and float(np.max(np.abs(a))) > MAX_ABS_WEIGHT:
                problems.append(f"weights/{name}: |value| up to {float(np.max(np.abs(a))):.3g}, beyond {MAX_ABS_WEIGHT:g}")
        elif name == "primitive_mask" and not bool(np.any(ds[()])):
            problems.append("weights/primitive_mask: no primitive left to choose")
    if layout is not None:
        problems += [f"weights/{n}: missing (the architecture has it)" for n in sorted(set(layout) - set(names))]
    return problems


def _validate(f: h5py.File) -> list[str]:
    """What is wrong with a model file's content (the hashes are checked beside, by the artifact layer)."""
    problems = [f"missing root attribute '{a}'" for a in ROOT_ATTRS if a not in f.attrs]
    if problems:
        return problems
    if WEIGHTS not in f or not isinstance(f[WEIGHTS], h5py.Group):
        return ["missing group /weights"]
    mode = f.attrs["mode"]
    mode = mode.decode() if isinstance(mode, bytes) else mode
    if mode not in MODES:
        problems.append(f"root attribute 'mode' is {mode!r}, not one of {', '.join(MODES)}")
    for name in ("best_epoch", "k", "n_points", "kept_primitives"):
        if _int(f.attrs[name]) is None:
            problems.append(f"root attribute {name!r} is {f.attrs[name]!r}, not an integer")
    layout = arch = None
    for name in ("history", "final"):
        try:
            _json(f, name)
        except ValueError as exc:
            problems.append(str(exc))
    try:
        arch = parse_architecture(_json(f, "architecture"))
        layout = expected_layout(arch)
    except ValueError as exc:
        problems.append(f"root attribute 'architecture': {exc}")
    if arch is not None:
        for name in ("k", "n_points"):
            if _int(f.attrs[name]) is not None and int(f.attrs[name]) != getattr(arch, name):
                problems.append(f"root attribute {name!r} is {int(f.attrs[name])}, the architecture has {getattr(arch, name)}")
    problems += _weight_problems(f, layout)
    if arch is not None and "config" in f.attrs:
        problems += _config_problems(f, arch)
    return problems


def _config_problems(f: h5py.File, arch: Architecture) -> list[str]:
    """The stored ``common`` section against the architecture (Nλ = pieces·λ, the image size)."""
    try:
        common = _json(f, "config").get("common")
    except (ValueError, AttributeError):
        return ["root attribute 'config' is not a JSON mapping"]
    if not isinstance(common, dict):
        return ["root attribute 'config' has no 'common' section"]
    problems = []
    pieces, lam, camera = common.get("pieces"), common.get("lam"), common.get("camera") or {}
    if isinstance(pieces, int) and isinstance(lam, int) and pieces * lam != arch.n_points:
        problems.append(f"config common.pieces·lam = {pieces}·{lam}, the architecture has Nλ = {arch.n_points}")
    for name in ("height", "width"):
        if isinstance(camera, dict) and name in camera and camera[name] != getattr(arch, name):
            problems.append(f"config common.camera.{name} = {camera[name]}, the architecture has {getattr(arch, name)}")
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


# --------------------------------------------------------------------------- reading


@dataclass
class ModelFile:
    """A model artifact in memory (every check passed)."""

    arrays: dict[str, np.ndarray]
    """State dict entries (name → array: float32, the mask bool)."""
    architecture: dict
    """Architecture JSON."""
    mode: str
    """Training mode (imitation | joint)."""
    history: list[dict]
    """Per-epoch records."""
    best_epoch: int
    """Epoch of the kept state."""
    final: dict
    """Final validation metrics of the kept state."""
    content_sha256: str
    """The content hash recomputed from what was read (equal to the stored one: it was checked)."""
    path: str
    """Where it was read from."""
    config: dict = dataclasses.field(default_factory=dict)
    """The provenance config (``common``, ``train``, ``mode``); its own hash was checked."""


def read_model_file(path: str | os.PathLike) -> ModelFile:
    """Read a model artifact after every check ``inspect`` runs: schema and version, the content,
    object and config hashes, each weight's name, shape, dtype (float32, the mask bool),
    finiteness and magnitude, the attributes' types. ArtifactError naming the file and the
    dataset or attribute otherwise; never unpickles."""
    with open_artifact(path, MODEL_SCHEMA, verify=True) as f:
        content = verified_content_sha256(f)
        try:
            arrays = {name: ds[()] for name, ds in f[WEIGHTS].items()}
        except OSError:  # verified a moment ago: the file changed under us
            raise ArtifactError(f"{path}: weights became unreadable while reading; corrupt file?") from None
        config = _json(f, "config") if "config" in f.attrs else {}
        return ModelFile(
            arrays=arrays, architecture=_json(f, "architecture"), mode=str(f.attrs["mode"]), history=_json(f, "history"),
            best_epoch=int(f.attrs["best_epoch"]), final=_json(f, "final"), content_sha256=content, path=str(path),
            config=config if isinstance(config, dict) else {},
        )


def network_from_arrays(arch: Architecture, arrays: dict[str, np.ndarray], where: str = "model"):
    """Build the network and load ``arrays`` into it, refusing missing, extra or misshapen entries."""
    import torch

    from e2eplan.model.network import PlannerNet

    want = expected_shapes(arch)
    have = {n: tuple(a.shape) for n, a in arrays.items()}
    for n in sorted(set(want) | set(have)):
        if want.get(n) != have.get(n):
            raise ArtifactError(f"{where}: weights/{n} has shape {have.get(n)}, the architecture expects {want.get(n)}")
    net = PlannerNet(arch, arrays["primitives"], arrays["primitive_mask"])
    net.load_state_dict({n: torch.as_tensor(np.asarray(a)) for n, a in arrays.items()}, strict=True)
    return net.eval()


def load_network(path: str | os.PathLike):
    """A model file → (network in eval mode, the file's record)."""
    mf = read_model_file(path)
    return network_from_arrays(parse_architecture(mf.architecture), mf.arrays, str(path)), mf


def trained_common(mf: ModelFile):
    """The ``common`` config a model was trained with (pieces, λ, limits, ρ, horizon, camera), as
    the configuration loader builds it (ArtifactError naming the file and the key otherwise)."""
    from e2eplan.common import CommonConfig
    from e2eplan.configlib import build

    section = mf.config.get("common")
    if not isinstance(section, dict):
        raise ArtifactError(f"{mf.path}: root attribute 'config' has no 'common' section")
    try:
        return build(CommonConfig, section, "common.")
    except ConfigError as exc:
        raise ArtifactError(f"{mf.path}: root attribute 'config': {exc}") from None


def load_trained(path: str | os.PathLike):
    """A model file → (network in eval mode, the file's record, the ``common`` config it was
    trained with). The one reader behind ``LearnedPlanner.from_files``, the sim's learned planner,
    the bench and ``train --init``."""
    net, mf = load_network(path)
    return net, mf, trained_common(mf)


# --------------------------------------------------------------------------- writing


def write_model(path: str | os.PathLike, net, *, mode: str, history: list[dict], best_epoch: int,
                final: dict, config: dict[str, Any], inputs: dict[str, str | os.PathLike]) -> None:
    """Write model.h5 atomically (schema e2eplan/model, provenance of config and inputs)."""
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    with write_artifact(path, MODEL_SCHEMA, config=config, inputs=inputs) as f:
        g = f.create_group(WEIGHTS, track_order=False)
        for name, a in sorted(state_arrays(net).items()):
            write_dataset(g, name, a)
        f.attrs["mode"] = mode
        f.attrs["architecture"] = json.dumps(net.arch.to_dict(), sort_keys=True)
        f.attrs["history"] = json.dumps(history, sort_keys=True)
        f.attrs["best_epoch"] = np.int64(best_epoch)
        f.attrs["final"] = json.dumps(final, sort_keys=True)
        f.attrs["k"] = np.int64(net.arch.k)
        f.attrs["n_points"] = np.int64(net.arch.n_points)
        f.attrs["kept_primitives"] = np.int64(int(net.primitive_mask.sum()))


__all__ = ["WEIGHTS", "ROOT_ATTRS", "MODES", "MAX_ABS_WEIGHT", "SETTINGS_KEYS", "MODEL_SCHEMA", "ModelFile", "state_arrays",
           "expected_layout", "expected_shapes", "parse_architecture", "read_model_file", "network_from_arrays", "load_network",
           "trained_common", "load_trained", "check_settings", "write_model"]
