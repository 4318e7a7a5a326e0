"""The experts artifact (schema ``e2eplan/experts``, DESIGN §4): schema, writer and reader.

Group ``/trajectories`` holds one row per recorded (verified) trajectory: an episode's steps
(``step`` ≥ 0, the attempt number) and, on train worlds, the expert's steps from perturbed starts
at those states (``step`` = -1, :mod:`e2eplan.expert.perturb`); group ``/summary`` holds the
counts of the run as attributes: ``attempted`` (replanning steps tried, perturbed starts
included), ``recorded``, ``failures`` (JSON: reason → count), ``episodes``,
``episodes_reached`` and ``perturbed`` (JSON: the perturbed starts' attempted, recorded,
failures; absent in files written before it).
Root attributes: ``pieces``, ``lam``, the limits (``limits`` JSON), ``rho``, ``drone_radius``,
``horizon``.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, fields
from typing import Any

import h5py
import numpy as np

from e2eplan.artifacts import DatasetSpec, Schema, open_artifact, register_schema, write_artifact, write_dataset
from e2eplan.errors import ArtifactError
from e2eplan.world.io import SPLITS

SPLIT_CODES = {name: code for code, name in enumerate(SPLITS)}
"""Split name → code stored in ``split`` columns (DESIGN §6: 0 train, 1 val, 2 test)."""

TRAJ = "trajectories/"
DATASETS = {
    TRAJ + "coeffs": DatasetSpec("f", ("M", "N", 6, 3)),
    TRAJ + "durations": DatasetSpec("f", ("M", "N")),
    TRAJ + "start_state": DatasetSpec("f", ("M", 3, 3)),
    TRAJ + "start_yaw": DatasetSpec("f", ("M",)),
    TRAJ + "goal": DatasetSpec("f", ("M", 3)),
    TRAJ + "world": DatasetSpec("iu", ("M",)),
    TRAJ + "split": DatasetSpec("iu", ("M",)),
    TRAJ + "episode": DatasetSpec("iu", ("M",)),
    TRAJ + "step": DatasetSpec("iu", ("M",)),
    TRAJ + "points": DatasetSpec("f", ("M", "NL", 3)),
    TRAJ + "box_center": DatasetSpec("f", ("M", "NL", 3)),
    TRAJ + "box_half": DatasetSpec("f", ("M", "NL", 3)),
    TRAJ + "energy": DatasetSpec("f", ("M",)),
    TRAJ + "cost": DatasetSpec("f", ("M",)),
}


# A record of named arrays with their shapes (expert/corridor.py's Corridor has the same shape): fields, not
# shared logic, so `duplicates` pairs them and they stay.
@dataclass
class ExpertTable:
    """All rows of an experts file as numpy arrays (shapes as DESIGN §4; world frame)."""

    coeffs: np.ndarray
    """(M, N, 6, 3) MINCO coefficients, ascending powers of local time."""
    durations: np.ndarray
    """(M, N) piece durations (s)."""
    start_state: np.ndarray
    """(M, 3, 3) rows p, v, a at the start (world)."""
    start_yaw: np.ndarray
    """(M,) heading of the planning frame at the start (rad)."""
    goal: np.ndarray
    """(M, 3) local goal (world)."""
    world: np.ndarray
    """(M,) index into the worlds file's sorted world names."""
    split: np.ndarray
    """(M,) split code of the world: 0 train, 1 val, 2 test."""
    episode: np.ndarray
    """(M,) episode number (global over the run)."""
    step: np.ndarray
    """(M,) replanning step within the episode; -1 for a perturbed start's row."""
    points: np.ndarray
    """(M, Nλ, 3) constraint points (world)."""
    box_center: np.ndarray
    """(M, Nλ, 3) centre of each constraint point's corridor box (world)."""
    box_half: np.ndarray
    """(M, Nλ, 3) half extents of each constraint point's box (world axes)."""
    energy: np.ndarray
    """(M,) ∫‖jerk‖² dt."""
    cost: np.ndarray
    """(M,) objective J at the solution."""

    def __len__(self) -> int:
        return int(self.durations.shape[0])

    @classmethod
    def empty(cls, pieces: int, lam: int) -> "ExpertTable":
        n, nl = pieces, pieces * lam
        z = np.zeros
        return cls(
            coeffs=z((0, n, 6, 3)), durations=z((0, n)), start_state=z((0, 3, 3)), start_yaw=z(0), goal=z((0, 3)),
            world=z(0, np.int32), split=z(0, np.int8), episode=z(0, np.int32), step=z(0, np.int32),
            points=z((0, nl, 3)), box_center=z((0, nl, 3)), box_half=z((0, nl, 3)), energy=z(0), cost=z(0),
        )

    @classmethod
    def concat(cls, tables: list["ExpertTable"]) -> "ExpertTable":
        return cls(**{f.name: np.concatenate([getattr(t, f.name) for t in tables]) for f in fields(cls)})

    def take(self, index: np.ndarray) -> "ExpertTable":
        return ExpertTable(**{f.name: getattr(self, f.name)[index] for f in fields(self)})


_DTYPES = {"world": np.int32, "split": np.int8, "episode": np.int32, "step": np.int32}


def _validate(f: h5py.File) -> list[str]:
    problems = [f"missing root attribute '{a}'" for a in ("pieces", "lam", "horizon") if a not in f.attrs]
    if problems:
        return problems
    g = f["trajectories"]
    n, nl = int(f.attrs.get("pieces", -1)), int(f.attrs.get("pieces", -1)) * int(f.attrs.get("lam", -1))
    if g["coeffs"].shape[1] != n:
        problems.append(f"coeffs has {g['coeffs'].shape[1]} pieces, attribute pieces = {n}")
    if g["points"].shape[1] != nl:
        problems.append(f"points has {g['points'].shape[1]} per trajectory, pieces*lam = {nl}")
    for name in ("coeffs", "durations", "points", "box_center", "box_half", "energy", "cost"):
        if g[name].shape[0] and not np.all(np.isfinite(g[name][()])):
            problems.append(f"trajectories/{name} has non-finite values")
    if g["durations"].shape[0] and np.any(g["durations"][()] <= 0):
        problems.append("trajectories/durations has non-positive durations")
    if g["box_half"].shape[0] and np.any(g["box_half"][()] < 0):
        problems.append("trajectories/box_half has negative half extents")
    M = g["durations"].shape[0]
    if M and np.any(g["world"][()] < 0):
        problems.append("trajectories/world has negative world indices")
    if M and not np.all(np.isin(g["split"][()], tuple(SPLIT_CODES.values()))):
        problems.append(f"trajectories/split has codes other than {sorted(SPLIT_CODES.values())}")
    if "summary" not in f:
        problems.append("missing group /summary")
    else:
        for attr in ("attempted", "recorded", "failures", "episodes", "episodes_reached"):
            if attr not in f["summary"].attrs:
                problems.append(f"/summary: missing attribute '{attr}'")
    return problems


def _summarize(f: h5py.File) -> dict[str, Any]:
    g = f["trajectories"]
    s = f["summary"].attrs
    split = g["split"][()]
    energy = g["energy"][()]
    return {
        "trajectories": int(g["durations"].shape[0]),
        "by_split": {name: int(np.sum(split == code)) for name, code in SPLIT_CODES.items()},
        "attempted": int(s["attempted"]),
        "recorded": int(s["recorded"]),
        "failures": json.loads(s["failures"]),
        "episodes": int(s["episodes"]),
        "episodes_reached": int(s["episodes_reached"]),
        "perturbed": json.loads(s["perturbed"]) if "perturbed" in s else None,
        "energy_mean": float(energy.mean()) if energy.size else None,
        "duration_mean_s": float(g["durations"][()].sum(1).mean()) if energy.size else None,
    }


EXPERTS_SCHEMA = register_schema(
    Schema(name="e2eplan/experts", version=1, datasets=DATASETS, validate=_validate, summarize=_summarize)
)


def write_experts(
    path: str | os.PathLike,
    table: ExpertTable,
    *,
    summary: dict[str, Any],
    attrs: dict[str, Any],
    config: dict[str, Any],
    inputs: dict[str, str | os.PathLike],
) -> None:
    """Write an experts artifact. ``summary``: attempted, recorded, failures (dict), episodes,
    episodes_reached. ``attrs``: pieces, lam, limits (dict), rho, drone_radius, horizon, ..."""
    with write_artifact(path, EXPERTS_SCHEMA, config=config, inputs=inputs) as f:
        g = f.create_group("trajectories")
        for fld in fields(table):
            data = getattr(table, fld.name)
            data = data.astype(_DTYPES.get(fld.name, np.float64))
            write_dataset(g, fld.name, data)
        s = f.create_group("summary")
        for key, value in sorted(summary.items()):
            s.attrs[key] = json.dumps(value, sort_keys=True) if isinstance(value, dict) else value
        for key, value in sorted(attrs.items()):
            f.attrs[key] = json.dumps(value, sort_keys=True) if isinstance(value, dict) else value


def read_experts(path: str | os.PathLike) -> tuple[ExpertTable, dict[str, Any]]:
    """All rows and the root attributes (limits decoded from JSON) of an experts artifact.

    The whole file is verified first (dataset shapes and dtypes, finite values, positive
    durations, codes in range, stored hashes): a changed or malformed file is refused by name."""
    with open_artifact(path, EXPERTS_SCHEMA, verify=True) as f:
        if "trajectories" not in f:
            raise ArtifactError(f"{path}: missing group /trajectories")
        g = f["trajectories"]
        missing = [fl.name for fl in fields(ExpertTable) if fl.name not in g]
        if missing:
            raise ArtifactError(f"{path}: missing dataset trajectories/{missing[0]}")
        table = ExpertTable(**{fl.name: g[fl.name][()] for fl in fields(ExpertTable)})
        attrs = {k: f.attrs[k] for k in f.attrs.keys()}
        if "limits" in attrs:
            attrs["limits"] = json.loads(attrs["limits"])
        attrs = {k: (v.item() if isinstance(v, np.generic) else v) for k, v in attrs.items()}
        return table, attrs
