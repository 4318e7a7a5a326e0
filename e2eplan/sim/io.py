"""The rollout artifact (schema ``e2eplan/rollout``, DESIGN §12): one closed-loop episode.

Datasets (world frame, float64): ``time`` (K,), ``position`` (K, 3), ``velocity`` (K, 3),
``quaternion`` (K, 4, x y z w) of the body at the logging rate; group ``/plans`` with one row per
replan: ``time`` (P,), ``latency_ms`` (P,), ``objective`` (P,) (energy + ρΣT; NaN where not ok),
``ok`` (P,) bool. Root attributes: ``world``, ``planner``, ``seed``, ``start`` (3,), ``goal`` (3,),
``reached``, ``collided`` (the body's sphere of ``body_radius`` met an obstacle, the ground or the
ceiling), ``flight_time`` (s), ``min_clearance`` (m, body centre to the nearest obstacle surface).

Extras beyond DESIGN §12: ``reference`` (K, 3) the tracked reference position; in ``/plans`` (one
row per plan call; :class:`~e2eplan.sim.rollout.Rollout`'s ``plan_*`` fields):
``latency/<part>`` (P,) per part of the call, ``reason`` (P,) failure reason ('' when ok),
``action`` (P,) one of :data:`~e2eplan.sim.rollout.ACTIONS`, ``coeffs`` (P, N, 6, 3) and
``durations`` (P, N) of each successful plan (zeros otherwise), and (version 2) the latency in
the loop: ``latency_used_ms`` (P,) the simulated latency, ``state_time`` (P,) the time of the
predicted state planned from, ``takeover`` (P,) when the result took over (NaN: never), the brake:
``brake`` (P,) one of :data:`~e2eplan.sim.rollout.BRAKES`, ``brake_deviation`` (P,) m, and
``safe_until`` (P,) s of a failed call's takeover (NaN elsewhere); root attributes ``end_reason``,
``body_radius``, ``mean_speed``, ``latency`` ('none' | 'fixed' | 'measured') and ``latency_ms``.

``latency_ms`` is wall-clock (and so, with ``measured`` latency, is the whole flight): two runs of
the same episode with ``none`` or ``fixed`` latency differ only there (and in the hash).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from e2eplan.artifacts import DatasetSpec, Schema, open_artifact, register_schema, write_artifact, write_dataset
from e2eplan.errors import ArtifactError
from e2eplan.sim.config import LATENCIES
from e2eplan.sim.rollout import ACTIONS, BRAKES, END_REASONS, Rollout

DATASETS = {
    # the K simulator steps, then one row per plan (P)
    "time": DatasetSpec("f", ("K",)),
    **{name: DatasetSpec("f", ("K", n)) for name, n in (("position", 3), ("velocity", 3), ("quaternion", 4))},
    **{f"plans/{name}": DatasetSpec(kind, ("P",)) for name, kind in (("time", "f"), ("latency_ms", "f"), ("objective", "f"), ("ok", "b"))},
}
ROOT_ATTRS = ("world", "planner", "seed", "start", "goal", "reached", "collided", "flight_time", "min_clearance")
"""Root attributes DESIGN §12 requires."""


def _validate(f: h5py.File) -> list[str]:
    return rollout_problems(f)


def rollout_problems(f: h5py.Group, where: str = "") -> list[str]:
    """The value checks of one episode stored by :func:`write_rollout_group` in ``f`` (a rollout
    file's root, or one episode group of the bench's rollouts.h5): each problem named by its path,
    ``where`` put in front (e.g. ``"episodes/00003/"``)."""
    missing = [n for n in DATASETS if not isinstance(f.get(n), h5py.Dataset)]
    if missing:
        return [f"{where}{n} is missing" for n in missing]
    attrs = "root attribute" if not where else f"attribute of {where.rstrip('/')}"
    problems = [f"missing {attrs} '{a}'" for a in ROOT_ATTRS if a not in f.attrs]
    problems += _group_problems(f)
    return [p if not where or p.startswith("missing ") else f"{where}{p}" for p in problems]


def _group_problems(f: h5py.Group) -> list[str]:
    problems = []
    for name in ("time", "position", "velocity", "quaternion", "plans/time", "plans/latency_ms"):
        if f[name].size and not np.all(np.isfinite(f[name][()])):
            problems.append(f"{name} has non-finite values")
    t = f["time"][()]
    if t.size > 1 and np.any(np.diff(t) <= 0):
        problems.append("time is not increasing")
    q = f["quaternion"][()]
    if q.size and np.max(np.abs(np.linalg.norm(q, axis=1) - 1.0)) > 1e-6:
        problems.append("quaternion rows are not unit")
    ok = f["plans/ok"][()]
    obj = f["plans/objective"][()]
    if ok.size and not np.all(np.isfinite(obj[ok])):
        problems.append("plans/objective is not finite where ok")
    if not problems and bool(f.attrs.get("reached", False)) and bool(f.attrs.get("collided", False)):
        problems.append("reached and collided both set")
    g = f["plans"]
    for name, allowed in (("action", ACTIONS), ("brake", BRAKES)):
        if name in g:
            bad = sorted({_text(x) for x in g[name][()]} - set(allowed))
            if bad:
                problems.append(f"plans/{name} has {bad[0]!r}, not one of {allowed}")
    if "takeover" in g:
        late = g["takeover"][()] - g["time"][()]
        if np.any(late[np.isfinite(late)] < -1e-9):
            problems.append("plans/takeover precedes its plans/time")
    if "latency" in f.attrs and str(f.attrs["latency"]) not in LATENCIES:
        problems.append(f"latency {str(f.attrs['latency'])!r} not one of {LATENCIES}")
    return problems


def _text(x) -> str:
    return x.decode() if isinstance(x, bytes) else str(x)


def _summarize(f: h5py.File) -> dict[str, Any]:
    ok = f["plans/ok"][()]
    lat = f["plans/latency_ms"][()]
    obj = f["plans/objective"][()]
    pos = f["position"][()]
    out = {
        "world": str(f.attrs["world"]), "planner": str(f.attrs["planner"]), "seed": int(f.attrs["seed"]),
        "end_reason": str(f.attrs.get("end_reason", "")),
        "reached": bool(f.attrs["reached"]), "collided": bool(f.attrs["collided"]),
        "flight_time_s": float(f.attrs["flight_time"]), "min_clearance_m": float(f.attrs["min_clearance"]),
        "mean_speed": float(f.attrs.get("mean_speed", np.nan)),
        "replans": int(ok.size), "plans_ok": int(ok.sum()),
        "objective_mean": float(np.mean(obj[ok])) if ok.any() else None,
        "latency_ms": {"mean": float(lat.mean()), "p50": float(np.percentile(lat, 50)),
                       "p95": float(np.percentile(lat, 95))} if lat.size else None,
    }
    g = f["plans"]
    if "action" in g:
        actions = [_text(x) for x in g["action"][()]]
        out["actions"] = {a: actions.count(a) for a in ACTIONS if a in actions}
    if "brake" in g:
        brakes = [_text(x) for x in g["brake"][()]]
        out["brakes"] = {b: brakes.count(b) for b in BRAKES if b and b in brakes}
    if "latency" in f.attrs:
        out["latency"] = {"mode": str(f.attrs["latency"]), "fixed_ms": float(f.attrs.get("latency_ms", 0.0))}
        if "latency_used_ms" in g and g["latency_used_ms"].size:
            out["latency"]["used_ms_mean"] = float(np.nanmean(g["latency_used_ms"][()]))
    if "reference" in f and pos.size:
        err = np.linalg.norm(pos - f["reference"][()], axis=1)
        out["tracking_error_m"] = {"rms": float(np.sqrt(np.mean(err ** 2))), "max": float(err.max())}
    return out


ROLLOUT_SCHEMA = register_schema(
    Schema(name="e2eplan/rollout", version=2, datasets=DATASETS, validate=_validate, summarize=_summarize)
)


PLAN_FLOATS = {"latency_used_ms": "plan_latency_used_ms", "state_time": "plan_state_time", "takeover": "plan_takeover",
               "brake_deviation": "plan_brake_deviation", "safe_until": "plan_safe_until"}
"""``/plans`` datasets (version 2) → the :class:`Rollout` field each holds (P,) float64."""


def write_rollout_group(g: h5py.Group, rollout: Rollout, *, body_radius: float) -> None:
    """One episode's datasets, ``plans`` group and attributes into ``g`` (a file's root, or one
    group of the bench's ``e2eplan/rollouts``): the layout of schema ``e2eplan/rollout``."""
    r = rollout
    for name in ("time", "position", "velocity", "quaternion", "reference"):
        write_dataset(g, name, np.asarray(getattr(r, name), dtype=np.float64))
    pg = g.create_group("plans")
    write_dataset(pg, "time", r.plan_time.astype(np.float64))
    write_dataset(pg, "latency_ms", r.plan_latency_ms.astype(np.float64))
    write_dataset(pg, "objective", r.plan_objective.astype(np.float64))
    write_dataset(pg, "ok", r.plan_ok.astype(bool))
    write_dataset(pg, "reason", np.array(r.plan_reason, dtype=h5py.string_dtype()).reshape(-1))
    write_dataset(pg, "action", np.array(r.plan_action, dtype=h5py.string_dtype()).reshape(-1))
    write_dataset(pg, "coeffs", r.plan_coeffs.astype(np.float64))
    write_dataset(pg, "durations", r.plan_durations.astype(np.float64))
    for name, field in PLAN_FLOATS.items():
        write_dataset(pg, name, np.asarray(getattr(r, field), dtype=np.float64).reshape(-1))
    write_dataset(pg, "brake", np.array(r.plan_brake, dtype=h5py.string_dtype()).reshape(-1))
    lat = pg.create_group("latency")
    for part, v in sorted(r.plan_parts_ms.items()):
        write_dataset(lat, part, np.asarray(v, dtype=np.float64))
    g.attrs["world"] = r.world
    g.attrs["planner"] = r.planner
    g.attrs["seed"] = np.int64(r.seed)
    g.attrs["start"] = np.asarray(r.start, dtype=np.float64)
    g.attrs["goal"] = np.asarray(r.goal, dtype=np.float64)
    g.attrs["reached"] = bool(r.reached)
    g.attrs["collided"] = bool(r.collided)
    g.attrs["flight_time"] = float(r.flight_time)
    g.attrs["min_clearance"] = float(r.min_clearance)
    g.attrs["end_reason"] = r.end_reason
    g.attrs["body_radius"] = float(body_radius)
    g.attrs["mean_speed"] = float(r.mean_speed)
    g.attrs["latency"] = str(r.latency)
    g.attrs["latency_ms"] = float(r.latency_ms)


def write_rollout(path: str | os.PathLike, rollout: Rollout, *, body_radius: float, config: dict[str, Any],
                  inputs: dict[str, str | os.PathLike]) -> Path:
    """Write one episode as schema ``e2eplan/rollout`` (atomic)."""
    with write_artifact(path, ROLLOUT_SCHEMA, config=config, inputs=inputs) as f:
        write_rollout_group(f, rollout, body_radius=body_radius)
    return Path(path)


def read_rollout_group(f: h5py.Group, where: str) -> Rollout:
    """The episode stored in ``f`` by :func:`write_rollout_group` (``wall_s`` empty); ``where``
    names it in errors. Datasets added to the layout later read as unknown when missing (NaN, '';
    ``latency`` 'none'), so a bench group written before them still reads."""
    g = f["plans"]
    P = g["time"].shape[0]
    K = f["time"].shape[0]

    def strings(name: str) -> list[str]:
        if name not in g:
            return [""] * P
        return [_text(s) for s in g[name][()]]

    end = str(f.attrs.get("end_reason", "reached" if f.attrs["reached"] else "collision" if f.attrs["collided"] else "timeout"))
    if end not in END_REASONS:
        raise ArtifactError(f"{where}: end_reason {end!r} not one of {END_REASONS}")
    N = g["coeffs"].shape[1] if "coeffs" in g else 0
    return Rollout(
        time=f["time"][()], position=f["position"][()], velocity=f["velocity"][()], quaternion=f["quaternion"][()],
        reference=f["reference"][()] if "reference" in f else np.full((K, 3), np.nan),
        plan_time=g["time"][()], plan_latency_ms=g["latency_ms"][()],
        plan_parts_ms={k: v[()] for k, v in g["latency"].items()} if "latency" in g else {},
        plan_objective=g["objective"][()], plan_ok=g["ok"][()].astype(bool),
        plan_reason=strings("reason"), plan_action=strings("action"),
        plan_coeffs=g["coeffs"][()] if "coeffs" in g else np.zeros((P, 0, 6, 3)),
        plan_durations=g["durations"][()] if "durations" in g else np.zeros((P, N)),
        world=str(f.attrs["world"]), planner=str(f.attrs["planner"]), seed=int(f.attrs["seed"]),
        start=np.asarray(f.attrs["start"], dtype=np.float64), goal=np.asarray(f.attrs["goal"], dtype=np.float64),
        reached=bool(f.attrs["reached"]), collided=bool(f.attrs["collided"]),
        flight_time=float(f.attrs["flight_time"]), min_clearance=float(f.attrs["min_clearance"]), end_reason=end,
        **{field: g[name][()] for name, field in PLAN_FLOATS.items() if name in g},
        plan_brake=strings("brake"), latency=str(f.attrs.get("latency", "none")),
        latency_ms=float(f.attrs.get("latency_ms", 0.0)),
    )


def read_rollout(path: str | os.PathLike) -> Rollout:
    """Read a rollout artifact back (``wall_s`` empty)."""
    with open_artifact(path, ROLLOUT_SCHEMA) as f:
        missing = [n for n in DATASETS if n not in f] + [a for a in ROOT_ATTRS if a not in f.attrs]
        if missing:
            raise ArtifactError(f"{path}: missing {missing[0]}")
        return read_rollout_group(f, os.fspath(path))
