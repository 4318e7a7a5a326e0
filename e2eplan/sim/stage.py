"""``e2eplan fly``: ``main(params, worlds, world, planner, seed, out, ...)`` flies one episode and
writes it as schema ``e2eplan/rollout`` (and optionally a PNG of the flown path); ``latency`` /
``latency_ms`` (``--latency none|fixed|measured``, ``--latency-ms``) replace ``sim.latency`` /
``sim.latency_ms``, so the rollout's stored config says how latency entered the loop."""

from __future__ import annotations

import dataclasses
import math
import os
from pathlib import Path
from typing import TYPE_CHECKING, Optional

from e2eplan.configlib import stage_config
from e2eplan.registry import Input, Option, Output, Picture, Stage, recorded_input
from e2eplan.errors import ConfigError, E2eplanError
from e2eplan.sim.config import LATENCIES, Latency
from e2eplan.sim.loop import fly, fly_settings
from e2eplan.sim.planners.base import PLANNERS, LoopPlanner, PlannerKind
from e2eplan.world.io import WorldRecord, read_worlds
from e2eplan.world.stage import WORLDS, world_name

if TYPE_CHECKING:  # the Params aggregate sits on top (it imports every stage's config)
    from e2eplan.config import Params


def find_world(worlds: str | os.PathLike, name: str) -> WorldRecord:
    """The named world of a worlds file (one-line error naming the first few there)."""
    records = read_worlds(worlds)
    for rec in records:
        if rec.name == name:
            return rec
    shown = ", ".join(r.name for r in records[:5]) + (", …" if len(records) > 5 else "")
    raise E2eplanError(f"{worlds}: no world named {name!r} (there: {shown})")


def planner_from_params(kind: str | PlannerKind, params: Params, model: str | os.PathLike | None = None) -> LoopPlanner:
    """The planner to fly: 'classical' here; the learned ones are wired by the benchmark's package."""
    try:
        kind = PlannerKind(kind)
    except ValueError:
        raise ConfigError(f"unknown planner {kind!r} (choose from {', '.join(PLANNERS)})") from None
    if kind is PlannerKind.CLASSICAL:
        from e2eplan.expert.stage import settings_of
        from e2eplan.sim.planners.classical import ClassicalPlanner

        return ClassicalPlanner(settings_of(params), params.record_experts, params.sim.classical, params.common.camera)
    if model is None:
        raise ConfigError(f"planner {kind.value!r} needs --model model.h5")
    try:
        from e2eplan.model import LearnedPlanner  # noqa: F401  (the train issue's package)
    except ImportError:
        raise E2eplanError(f"planner {kind.value!r} needs e2eplan.model, which this build does not have; "
                           "the bench wires LearnedPlanner into e2eplan.sim.planners.learned.PlanningFrameAdapter") from None
    from e2eplan.sim.planners.learned import learned_planner  # the bench's wiring: the model file alone suffices

    return learned_planner(kind, params.common, params.bench, model)


def with_latency(params: Params, latency: str | Latency | None = None, latency_ms: float | None = None) -> Params:
    """``params`` with ``sim.latency`` / ``sim.latency_ms`` replaced where given (ConfigError, one line,
    on an unknown mode or a figure outside [0, 10000] ms)."""
    sim = params.sim
    if latency is not None:
        try:
            sim = dataclasses.replace(sim, latency=Latency(latency).value)
        except ValueError:
            raise ConfigError(f"--latency must be one of {', '.join(LATENCIES)}, got {latency!r}") from None
    if latency_ms is not None:
        ms = float(latency_ms)
        if not (math.isfinite(ms) and 0.0 <= ms <= 1e4):
            raise ConfigError(f"--latency-ms must be in [0, 10000] ms, got {latency_ms!r}")
        sim = dataclasses.replace(sim, latency_ms=ms)
    return params if sim is params.sim else dataclasses.replace(params, sim=sim)


def main(params: Params, worlds: str | os.PathLike, world: str, planner: str, seed: int, out: str | os.PathLike,
         *, model: str | os.PathLike | None = None, png: str | os.PathLike | None = None,
         latency: str | Latency | None = None, latency_ms: float | None = None) -> Path:
    """Fly one episode of ``planner`` in world ``world`` from episode seed ``seed``; write ``out``."""
    from e2eplan.sim.io import write_rollout

    params = with_latency(params, latency, latency_ms)
    rec = find_world(worlds, world)
    pl = planner_from_params(planner, params, model)
    rollout = fly(rec.world, pl, seed, fly_settings(params), world_name=rec.name)
    inputs: dict[str, str | os.PathLike] = {"worlds": worlds}
    if model is not None:
        inputs["model"] = model
    out = write_rollout(out, rollout, body_radius=params.sim.quadrotor.body_radius,
                        config=stage_config(params, "common", "record_experts", "sim"), inputs=inputs)
    if png is not None:
        from e2eplan.sim.plot import save_rollout_png

        save_rollout_png(rollout, rec.world, png, drone_radius=params.common.drone_radius)
    return out


def quiet_pybullet() -> None:
    """Import PyBullet with its build-time banner silenced, so that an error is the only line on stderr."""
    try:
        from e2eplan.render.pybullet_renderer import import_pybullet

        import_pybullet()
    except ImportError:  # pragma: no cover - the simulator's own import names what is missing
        pass


def picture(file: Path, info: dict):
    """The flown path over the world's top view (reads the worlds file the rollout was flown in)."""
    from e2eplan.sim.io import read_rollout
    from e2eplan.sim.plot import save_rollout_png

    rollout = read_rollout(file)
    rec = find_world(recorded_input(file, info, "worlds"), rollout.world)
    radius = float(((info.get("config") or {}).get("common") or {}).get("drone_radius", 0.0))
    return lambda png: save_rollout_png(rollout, rec.world, png, drone_radius=radius)


def _check(params: Params, v: dict, inputs: list) -> None:
    with_latency(params, v["latency"], v["latency_ms"])
    world_name(v["worlds"], v["world"])


def _run(params: Params, v: dict) -> Path:
    quiet_pybullet()
    return main(params, v["worlds"], world_name(v["worlds"], v["world"]), v["planner"], v["seed"], v["out"], model=v["model"],
                latency=v["latency"], latency_ms=v["latency_ms"])


STAGE = Stage(
    name="fly",
    help="Fly one closed-loop episode (PyBullet quadrotor, depth camera, receding-horizon planner) across a world.",
    inputs=(WORLDS, Input("--model", "e2eplan/model", "Model artifact for the learned planners.")),
    output=Output("e2eplan/rollout", "flight.h5", "Output rollout (schema e2eplan/rollout)."),
    sections=("common", "record_experts", "sim", "bench"),  # bench: the learned planners' top_k, fallback_k
    main=main,
    picture=Picture(picture, help="Also draw the flown path over the world's top view."),
    options=(
        Option("--world", str, ..., "The world to fly in, by name (e.g. world_0007) or index (0, 1, ...)."),
        Option("--planner", str, "classical", "classical, learned or learned-noopt."),
        Option("--seed", int, 0, "Episode seed: picks the start edge, start and goal (and camera noise).",
               limits={"min": 0, "max": 2**63 - 1}),
        Option("--latency", Optional[str], None, "How plan latency enters the loop: none, fixed (--latency-ms, deterministic) "
               "or measured (wall clock). Default: sim.latency."),
        Option("--latency-ms", Optional[float], None,
               "The fixed latency (ms; the first call's prediction for measured). Default: sim.latency_ms."),
    ),
    run=_run,
    check=_check,
)
