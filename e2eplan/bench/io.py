"""The benchmark's artifacts: ``e2eplan/predictions`` (ablation) and ``e2eplan/rollouts`` (closed loop).

**predictions.h5** (DESIGN §9): root ``sample`` (S,) row in dataset.h5, ``world`` (S,) world index,
``position`` (S, 3) and ``yaw`` (S,) of each sample's planning frame in the world, and (extra)
``label_primitive`` (S,); one group per model, ``/imitation`` and ``/joint``, with per sample
``cube_center`` (S, Nλ, 3) and ``cube_half`` (S, Nλ) (planning frame), ``coeffs`` (S, N, 6, 3) and
``durations`` (S, N) of the optimised trajectory (planning frame), ``converged`` (S,) (the planner's
``ok``: converged and feasible), ``safe`` (S,) (all Nλ cubes safe: exact box test against the
obstacles inflated by ``drone_radius``), ``energy`` (S,) ∫‖jerk‖² dt, and (extras) ``objective``
(S,) energy + ρΣT, ``primitive`` (S,). Root attributes ``drone_radius``, ``rho``, ``top_k``. No
wall-clock time: the file is byte-identical for the same inputs.

**rollouts.h5**: every episode of the closed loop. One group ``/episodes/<00000>`` per episode, with
the datasets of schema ``e2eplan/rollout`` (DESIGN §12; same names, the extras of
:mod:`e2eplan.sim.io` included) and its root attributes as the group's attributes, plus
``speed_limit`` (m/s), ``sweep`` (bool: flown for the speed sweep only), ``event`` ('contact',
'near_miss' or ''), ``event_time`` (s), ``cause`` (one of :data:`CAUSES` or ''), ``end_cause`` (one
of :data:`END_CAUSES` for a timeout or stall, else ''), ``rho`` (the episode's time weight),
``latency`` and ``latency_fixed_ms`` (how latency entered the loop, ``sim.latency``/``latency_ms``),
``max_speed`` and ``open_speed`` (m/s: the largest logged speed, the mean speed on open stretches,
:func:`e2eplan.bench.closed_loop.speed_summary`; NaN when it had none); for the learned
planners, ``plans/cube_center`` (P, Nλ, 3), ``plans/cube_half`` (P, Nλ) (the chosen corridor,
planning frame), ``plans/frame_position`` (P, 3), ``plans/frame_yaw`` (P,) (each call's planning
frame), ``plans/primitive`` (P,). Root table (one row per episode, in group order): ``planner``,
``world`` (strings), ``seed``, ``speed_limit``, ``sweep``, ``reached``, ``collided``; root attribute
``latency_calibration`` (JSON: per planner the calibrated fixed latency and how it was measured,
:mod:`e2eplan.bench.calibrate`). Latencies are
wall-clock, so two runs differ there (and in the content hash) only, as in ``wall_s``
(the episode's wall-clock seconds).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from e2eplan.artifacts import DatasetSpec, Schema, open_artifact, register_schema, write_artifact, write_dataset
from e2eplan.errors import ArtifactError
from e2eplan.bench.attribution import CAUSES, END_CAUSES  # noqa: F401  (re-exported)
from e2eplan.sim.io import read_rollout_group, rollout_problems, write_rollout_group
from e2eplan.sim.loop import Rollout

MODELS = ("imitation", "joint")
"""The ablation's groups: the imitation (w/o Opt.) and the joint (w/ Opt.) model."""

GATED_MODELS = ("imitation_gate", "joint_gate")
"""Optional groups: the same two models with the run-time depth gate choosing among their top-k
(DESIGN §9: a run-time part, reported beside the table, not in its definition)."""


def present_models(container) -> tuple[str, ...]:
    """The ablation groups present in ``container`` (an h5py file or a dict): MODELS, then the gated ones."""
    return MODELS + tuple(m for m in GATED_MODELS if m in container)

EVENTS = ("contact", "near_miss")
"""What an episode's ``event`` can be (besides '')."""


# ============================================================================ predictions


def _pred_validate(f: h5py.File) -> list[str]:
    problems = [f"missing group /{m}" for m in MODELS if m not in f]
    if problems:
        return problems
    S = f["sample"].shape[0]
    for m in present_models(f):
        for name in ("cube_center", "cube_half", "coeffs", "durations", "converged", "safe", "energy"):
            if name not in f[m]:
                problems.append(f"missing {m}/{name}")
            elif f[m][name].shape[0] != S:
                problems.append(f"{m}/{name} has {f[m][name].shape[0]} rows, sample has {S}")
        if not problems:
            conv = f[m]["converged"][()].astype(bool)
            if conv.any() and not np.all(np.isfinite(f[m]["energy"][()][conv])):
                problems.append(f"{m}/energy is not finite where converged")
    return problems


def _pred_summarize(f: h5py.File) -> dict[str, Any]:
    out: dict[str, Any] = {"samples": int(f["sample"].shape[0])}
    for m in present_models(f):
        if m in f:
            conv = f[m]["converged"][()].astype(bool)
            e = f[m]["energy"][()]
            out[m] = {"safety_ratio": float(np.mean(f[m]["safe"][()])) if conv.size else None,
                      "converged": float(np.mean(conv)) if conv.size else None,
                      "energy": float(np.mean(e[conv])) if conv.any() else None}
    return out


PREDICTIONS_SCHEMA = register_schema(Schema(
    name="e2eplan/predictions", version=1,
    datasets={"sample": DatasetSpec("iu", ("S",)), "world": DatasetSpec("iu", ("S",)),
              "position": DatasetSpec("f", ("S", 3)), "yaw": DatasetSpec("f", ("S",))},
    validate=_pred_validate, summarize=_pred_summarize))


@dataclass
class ModelPredictions:
    """One model's predictions on the test samples (planning frames)."""

    cube_center: np.ndarray
    """(S, Nλ, 3)."""
    cube_half: np.ndarray
    """(S, Nλ)."""
    coeffs: np.ndarray
    """(S, N, 6, 3)."""
    durations: np.ndarray
    """(S, N)."""
    converged: np.ndarray
    """(S,) bool."""
    safe: np.ndarray
    """(S,) bool."""
    energy: np.ndarray
    """(S,)."""
    objective: np.ndarray
    """(S,) energy + ρΣT."""
    primitive: np.ndarray
    """(S,) int."""


@dataclass
class Predictions:
    """predictions.h5 in memory."""

    sample: np.ndarray
    """(S,) row in dataset.h5."""
    world: np.ndarray
    """(S,) world index."""
    position: np.ndarray
    """(S, 3) planning-frame origin (world)."""
    yaw: np.ndarray
    """(S,) planning-frame yaw (rad)."""
    label_primitive: np.ndarray
    """(S,) the expert's primitive."""
    models: dict[str, ModelPredictions]
    """'imitation' and 'joint'."""
    drone_radius: float
    rho: float
    top_k: int


def write_predictions(path: str | os.PathLike, p: Predictions, *, config: dict, inputs: dict) -> Path:
    with write_artifact(path, PREDICTIONS_SCHEMA, config=config, inputs=inputs) as f:
        write_dataset(f, "sample", p.sample.astype(np.int64))
        write_dataset(f, "world", p.world.astype(np.int64))
        write_dataset(f, "position", p.position.astype(np.float64))
        write_dataset(f, "yaw", p.yaw.astype(np.float64))
        write_dataset(f, "label_primitive", p.label_primitive.astype(np.int64))
        for m in present_models(p.models):
            g = f.create_group(m)
            mp = p.models[m]
            for name in ("cube_center", "cube_half", "coeffs", "durations", "energy", "objective"):
                write_dataset(g, name, np.asarray(getattr(mp, name), dtype=np.float64))
            write_dataset(g, "converged", mp.converged.astype(bool))
            write_dataset(g, "safe", mp.safe.astype(bool))
            write_dataset(g, "primitive", mp.primitive.astype(np.int64))
        f.attrs["drone_radius"] = float(p.drone_radius)
        f.attrs["rho"] = float(p.rho)
        f.attrs["top_k"] = np.int64(p.top_k)
    return Path(path)


def read_predictions(path: str | os.PathLike) -> Predictions:
    with open_artifact(path, PREDICTIONS_SCHEMA) as f:
        problems = _pred_validate(f)
        if problems:
            raise ArtifactError(f"{path}: {problems[0]}")
        models = {}
        for m in present_models(f):
            g = f[m]
            models[m] = ModelPredictions(**{n: g[n][()] for n in ("cube_center", "cube_half", "coeffs", "durations", "energy", "objective", "primitive")},
                                         converged=g["converged"][()].astype(bool), safe=g["safe"][()].astype(bool))
        return Predictions(sample=f["sample"][()], world=f["world"][()], position=f["position"][()], yaw=f["yaw"][()],
                           label_primitive=f["label_primitive"][()], models=models,
                           drone_radius=float(f.attrs["drone_radius"]), rho=float(f.attrs["rho"]), top_k=int(f.attrs["top_k"]))


# ============================================================================ rollouts


@dataclass
class Episode:
    """One closed-loop episode of the benchmark."""

    rollout: Rollout
    """The flight (schema e2eplan/rollout fields)."""
    speed_limit: float
    """The planners' speed limit (m/s) of this episode."""
    sweep: bool
    """Flown for the speed sweep only (not part of the main table)."""
    calls: dict[str, np.ndarray] = field(default_factory=dict)
    """Learned planners: cube_center (P, Nλ, 3), cube_half (P, Nλ), frame_position (P, 3), frame_yaw (P,), primitive (P,)."""
    event: str = ""
    """'contact', 'near_miss' or ''."""
    event_time: float = float("nan")
    """Simulated time (s) of the contact or of the closest approach of a near miss."""
    cause: str = ""
    """One of :data:`CAUSES` for an event, else ''."""
    wall_s: float = float("nan")
    """Wall-clock seconds the episode took (physics, rendering, planning; for cost estimates)."""
    end_cause: str = ""
    """One of :data:`END_CAUSES` for a timeout or stall, else ''."""
    rho: float = float("nan")
    """The time weight ρ of the planners' objective in this episode."""
    latency: str = "none"
    """``sim.latency`` of the episode: 'none', 'fixed' or 'measured'."""
    latency_fixed_ms: float = 0.0
    """``sim.latency_ms`` of the episode (the planner's calibrated figure for 'fixed')."""
    max_speed: float = float("nan")
    """Largest logged speed, m/s."""
    open_speed: float = float("nan")
    """Mean logged speed on open stretches (m/s; NaN when none)."""


ROLLOUT_ATTRS = ("world", "planner", "seed", "start", "goal", "reached", "collided", "flight_time", "min_clearance",
                 "end_reason", "mean_speed")
CALL_NAMES = ("cube_center", "cube_half", "frame_position", "frame_yaw", "primitive")


def _roll_validate(f: h5py.File) -> list[str]:
    if "episodes" not in f:
        return ["missing group /episodes"]
    E = len(f["episodes"])
    problems = []
    for name in ("planner", "world", "seed", "speed_limit", "sweep", "reached", "collided"):
        if name not in f:
            problems.append(f"missing /{name}")
        elif f[name].shape[0] != E:
            problems.append(f"/{name} has {f[name].shape[0]} rows, /episodes has {E} groups")
    for key, g in f["episodes"].items():
        missing = [a for a in ROLLOUT_ATTRS if a not in g.attrs] + [n for n in ("time", "position", "plans/time", "plans/latency_ms", "plans/ok") if n not in g]
        if missing:
            problems.append(f"episodes/{key}: missing {missing[0]}")
            break
        problems += rollout_problems(g, f"episodes/{key}/")  # the values, as a single rollout file's
    return problems


def _roll_summarize(f: h5py.File) -> dict[str, Any]:
    planners = [s.decode() if isinstance(s, bytes) else str(s) for s in f["planner"][()]]
    sweep = f["sweep"][()].astype(bool)
    reached = f["reached"][()].astype(bool)
    out: dict[str, Any] = {"episodes": len(planners)}
    for p in dict.fromkeys(planners):
        sel = np.array([q == p for q in planners]) & ~sweep
        out[p] = {"episodes": int(sel.sum()), "success_rate": float(reached[sel].mean()) if sel.any() else None}
    return out


ROLLOUTS_SCHEMA = register_schema(Schema(name="e2eplan/rollouts", version=1, validate=_roll_validate, summarize=_roll_summarize))


def _strings(values) -> np.ndarray:
    return np.array([str(v) for v in values], dtype=h5py.string_dtype()).reshape(-1)


def write_rollouts(path: str | os.PathLike, episodes: list[Episode], *, body_radius: float, config: dict, inputs: dict,
                   latency_calibration: dict | None = None) -> Path:
    with write_artifact(path, ROLLOUTS_SCHEMA, config=config, inputs=inputs) as f:
        eg = f.create_group("episodes")
        for i, ep in enumerate(episodes):
            g = eg.create_group(f"{i:05d}")
            write_rollout_group(g, ep.rollout, body_radius=body_radius)
            pg = g["plans"]
            for name in CALL_NAMES:
                if name in ep.calls:
                    write_dataset(pg, name, ep.calls[name])
            a = g.attrs  # the bench's own, beside the rollout's
            a["speed_limit"], a["sweep"] = float(ep.speed_limit), bool(ep.sweep)
            a["event"], a["event_time"], a["cause"] = ep.event, float(ep.event_time), ep.cause
            a["wall_s"] = float(ep.wall_s)
            a["end_cause"], a["rho"] = ep.end_cause, float(ep.rho)
            a["latency"], a["latency_fixed_ms"] = ep.latency, float(ep.latency_fixed_ms)
            a["max_speed"], a["open_speed"] = float(ep.max_speed), float(ep.open_speed)
        write_dataset(f, "planner", _strings(e.rollout.planner for e in episodes))
        write_dataset(f, "world", _strings(e.rollout.world for e in episodes))
        write_dataset(f, "seed", np.array([e.rollout.seed for e in episodes], dtype=np.int64))
        write_dataset(f, "speed_limit", np.array([e.speed_limit for e in episodes], dtype=np.float64))
        write_dataset(f, "sweep", np.array([e.sweep for e in episodes], dtype=bool))
        write_dataset(f, "reached", np.array([e.rollout.reached for e in episodes], dtype=bool))
        write_dataset(f, "collided", np.array([e.rollout.collided for e in episodes], dtype=bool))
        f.attrs["body_radius"] = float(body_radius)
        f.attrs["latency_calibration"] = json.dumps(latency_calibration or {}, sort_keys=True)
    return Path(path)


def _read_episode(g: h5py.Group) -> Episode:
    r = read_rollout_group(g, f"{g.file.filename}: {g.name}")
    pg = g["plans"]
    a = g.attrs
    calls = {n: pg[n][()] for n in CALL_NAMES if n in pg}
    return Episode(rollout=r, speed_limit=float(a["speed_limit"]), sweep=bool(a["sweep"]), calls=calls,
                   event=str(a["event"]), event_time=float(a["event_time"]), cause=str(a["cause"]),
                   wall_s=float(a.get("wall_s", np.nan)), end_cause=str(a.get("end_cause", "")),
                   rho=float(a.get("rho", np.nan)), latency=str(a.get("latency", "none")),
                   latency_fixed_ms=float(a.get("latency_fixed_ms", 0.0)), max_speed=float(a.get("max_speed", np.nan)),
                   open_speed=float(a.get("open_speed", np.nan)))


def read_rollouts(path: str | os.PathLike) -> list[Episode]:
    """Every episode of a rollouts file, in order."""
    with open_artifact(path, ROLLOUTS_SCHEMA) as f:
        problems = _roll_validate(f)
        if problems:
            raise ArtifactError(f"{path}: {problems[0]}")
        return [_read_episode(f["episodes"][k]) for k in sorted(f["episodes"])]


def read_latency_calibration(path: str | os.PathLike) -> dict:
    """The ``latency_calibration`` record of a rollouts file ({} when absent or unreadable)."""
    with open_artifact(path, ROLLOUTS_SCHEMA) as f:
        raw = f.attrs.get("latency_calibration", "{}")
    try:
        out = json.loads(raw.decode() if isinstance(raw, bytes) else str(raw))
    except ValueError:
        raise ArtifactError(f"{path}: attribute latency_calibration is not JSON") from None
    if not isinstance(out, dict):
        raise ArtifactError(f"{path}: attribute latency_calibration is not a JSON object")
    return out
