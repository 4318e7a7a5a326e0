"""Network ↔ arrays: the weights of a :class:`~e2eplan.model.network.PlannerNet` as HDF5 datasets.

Order of calls: :func:`write_model` (inside the stage) / :func:`load_network` (a model file →
a network in eval mode, no unpickling). :func:`expected_shapes` gives the state-dict shapes an
architecture implies, which the reader and ``inspect`` check every weight against.
"""

from __future__ import annotations

import json
import os
from functools import lru_cache
from typing import Any

import numpy as np
import torch

from e2eplan.artifacts import write_artifact, write_dataset
from e2eplan.errors import ArtifactError
from e2eplan.model.config import Architecture
from e2eplan.model.network import PlannerNet
from e2eplan.train.io import MODEL_SCHEMA, WEIGHTS, ModelFile, read_model_file


def state_arrays(net: PlannerNet) -> dict[str, np.ndarray]:
    """The network's state dict as numpy arrays (float32; the mask as bool)."""
    out = {}
    for name, t in net.state_dict().items():
        a = t.detach().cpu().numpy()
        out[name] = a.astype(bool) if a.dtype == bool else a.astype(np.float32)
    return out


@lru_cache(maxsize=16)
def _shapes(arch_json: str) -> dict[str, tuple[int, ...]]:
    arch = Architecture.from_dict(json.loads(arch_json))
    net = PlannerNet(arch, np.zeros((arch.k, arch.n_points, 3), np.float32))
    return {n: tuple(t.shape) for n, t in net.state_dict().items()}


def expected_shapes(arch: dict | Architecture) -> dict[str, tuple[int, ...]]:
    """State-dict name → shape of the network an architecture describes."""
    d = arch.to_dict() if isinstance(arch, Architecture) else arch
    return _shapes(json.dumps(d, sort_keys=True))


def network_from_arrays(arch: Architecture, arrays: dict[str, np.ndarray], where: str = "model") -> PlannerNet:
    """Build the network and load ``arrays`` into it, refusing missing, extra or misshapen entries."""
    want = expected_shapes(arch)
    have = {n: tuple(a.shape) for n, a in arrays.items()}
    for n in sorted(set(want) | set(have)):
        if want.get(n) != have.get(n):
            raise ArtifactError(f"{where}: weights/{n} has shape {have.get(n)}, the architecture expects {want.get(n)}")
    net = PlannerNet(arch, arrays["primitives"], arrays["primitive_mask"])
    state = {n: torch.as_tensor(np.asarray(a)) for n, a in arrays.items()}
    net.load_state_dict(state, strict=True)
    return net.eval()


def load_network(path: str | os.PathLike) -> tuple[PlannerNet, ModelFile]:
    """A model file → (network in eval mode, the file's record)."""
    mf = read_model_file(path)
    try:
        arch = Architecture.from_dict(mf.architecture)
    except (KeyError, TypeError, ValueError) as exc:
        raise ArtifactError(f"{path}: architecture attribute is not a valid architecture ({exc})") from None
    return network_from_arrays(arch, mf.arrays, str(path)), mf


def load_trained(path: str | os.PathLike):
    """A model file → (network in eval mode, the file's record, the ``common`` config it was
    trained with: pieces, λ, limits, ρ). The one reader behind
    :meth:`e2eplan.model.planner.LearnedPlanner.from_files` and the sim's learned planner."""
    import h5py

    from e2eplan.config import CommonConfig, build

    net, mf = load_network(path)
    with h5py.File(path, "r") as f:
        config = json.loads(f.attrs["config"])
    return net, mf, build(CommonConfig, config.get("common", {}), "common.")


def write_model(path: str | os.PathLike, net: PlannerNet, *, mode: str, history: list[dict], best_epoch: int,
                final: dict, config: dict[str, Any], inputs: dict[str, str | os.PathLike]) -> None:
    """Write model.h5 atomically (schema e2eplan/model, provenance of config and inputs)."""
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
