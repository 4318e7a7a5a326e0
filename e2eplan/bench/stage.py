"""Stage bench: ``main(params, worlds, dataset, primitives, model, baseline, out)`` writes ``out/``.

0. Refuse an ``out`` that holds an input, contains the working directory, or is an existing
   folder with files the bench does not write (ConfigError, exit 2), before anything is read.
1. Check every input before anything is written (one-line errors): the dataset has test samples,
   the worlds are the dataset's and have test worlds, ``model`` is a joint and ``baseline`` an
   imitation model, both with the dataset's K and Nλ and the very primitive library given.
2. Ablation on the test split → ``predictions.h5`` (:mod:`e2eplan.bench.ablation`).
3. Each planner's fixed latency calibrated on this machine (:mod:`e2eplan.bench.calibrate`), then
   the closed loop on the test worlds → ``rollouts.h5`` (:mod:`e2eplan.bench.closed_loop`; sharded
   over ``workers`` processes or a Dask ``scheduler``; the same rollouts for any split of the work).
4. ``metrics.json`` recomputed from the two files (:mod:`e2eplan.bench.metrics`), ``report.md``
   and the plots (``paths.png``, ``latency.png``, ``speed.png``).

The folder is written atomically (:mod:`e2eplan.bench.outdir`): everything is built in a sibling
``<out>.tmp-<pid>`` and renamed into place when complete, so an exception, SIGINT or SIGTERM leaves
the old folder as it was (or nothing, and no folder created on the way).
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from e2eplan.configlib import stage_config
from e2eplan.errors import ArtifactError
from e2eplan.primitives.stage import PRIMITIVES
from e2eplan.registry import Input, Output, Stage
from e2eplan.world.stage import WORLDS

if TYPE_CHECKING:  # the Params aggregate sits on top (it imports every stage's config)
    from e2eplan.config import Params

METRICS = "metrics.json"
REPORT = "report.md"
PREDICTIONS = "predictions.h5"
ROLLOUTS = "rollouts.h5"
PLOTS = ("paths.png", "latency.png", "speed.png")
OUTPUTS = (METRICS, REPORT, PREDICTIONS, ROLLOUTS) + PLOTS
"""Every file the bench writes into its folder."""


@dataclass
class Inputs:
    """What the checks found."""

    test_rows: np.ndarray
    """Rows of dataset.h5 the ablation plans."""
    test_worlds: list[str]
    """Names of the test worlds."""


def _model_info(path, what: str):
    """(mode, K, Nλ, primitives, the ``common`` config it was trained with) of a model file, via
    its reader (hashes, shapes, values checked)."""
    from e2eplan.model.io import read_model_file, trained_common

    mf = read_model_file(path)
    arch = mf.architecture
    if "primitives" not in mf.arrays:
        raise ArtifactError(f"{path}: {what} has no weights/primitives")
    return mf.mode, int(arch["k"]), int(arch["n_points"]), mf.arrays["primitives"], trained_common(mf)


def check_bench_inputs(params: Params, worlds, dataset, primitives, model, baseline) -> Inputs:
    """Refuse inputs that do not belong together (ArtifactError, one line naming file and setting)."""
    from e2eplan.artifacts import open_artifact, require_attr_match, require_built_from, require_same_library
    from e2eplan.bench.ablation import split_test_rows
    from e2eplan.model.io import check_settings
    from e2eplan.expert.io import SPLIT_CODES
    from e2eplan.primitives.io import read_primitives
    from e2eplan.render.dataset_io import DATASET_SCHEMA
    from e2eplan.world.io import WORLDS_SCHEMA, read_worlds

    with open_artifact(dataset, DATASET_SCHEMA) as f:
        k, n_points = int(f.attrs["k"]), int(f.attrs["n_points"])
        split = f["split"][()]
    rows = split_test_rows(split, params.bench.max_test_samples)
    if rows.size == 0:
        raise ArtifactError(f"{dataset}: no test samples (split code {SPLIT_CODES['test']}); the ablation needs a test split")
    require_built_from(dataset, DATASET_SCHEMA, "worlds", worlds, WORLDS_SCHEMA, "rendered from", required=False, named_by="dataset")
    test_worlds = [r.name for r in read_worlds(worlds) if r.split == "test"]
    if params.bench.episodes_per_world and not test_worlds:
        raise ArtifactError(f"{worlds}: no test worlds; the closed loop flies the test worlds")
    lib = read_primitives(primitives)
    require_attr_match(primitives, "K (primitives) against the dataset's", k, lib.k)
    require_attr_match(primitives, "Nλ (points per primitive) against the dataset's", n_points, lib.n_points)
    for path, what, mode in ((model, "--model", "joint"), (baseline, "--baseline", "imitation")):
        found, mk, mn, prims, trained = _model_info(path, what)
        if found != mode:
            raise ArtifactError(f"{path}: {what} must be a model trained in {mode} mode, found a {found} model")
        require_attr_match(path, f"K of the {what} model against the dataset's", k, mk)
        require_attr_match(path, f"Nλ of the {what} model against the dataset's", n_points, mn)
        require_same_library(path, f"the {what} model", prims, primitives, lib.primitives)
        check_settings(trained, params.common, path, allow=("limits.v_max", "rho"))  # the speed limit and ρ are the bench's
    return Inputs(test_rows=rows, test_worlds=test_worlds)


def write_ablation(params: Params, worlds, dataset, model, baseline, rows: np.ndarray, out: Path) -> Path:
    from e2eplan.bench import ablation
    from e2eplan.bench.io import write_predictions
    from e2eplan.render.dataset_io import read_dataset
    from e2eplan.sim.planners.learned import load_learned
    from e2eplan.world.io import read_worlds

    b = params.bench
    data = read_dataset(dataset, rows=rows)
    world_list = [r.world for r in read_worlds(worlds)]
    planners = {}
    for suffix, gate in (("", False), ("_gate", True)):  # the table's definition, then with the run-time gate
        for name, path in (("imitation", baseline), ("joint", model)):
            planner = load_learned(path, top_k=b.top_k, optimize=True, gate=gate)[0]
            planner.arrival = False  # the table judges the network's cubes, not the arrival corridor
            planners[name + suffix] = planner
    pred = ablation.ablation_predictions(planners, data, np.arange(rows.size), world_list, params.common.drone_radius, b.top_k)
    pred.sample = rows.astype(np.int64)
    return write_predictions(out / PREDICTIONS, pred, config=stage_config(params, "common", "bench"),
                             inputs={"dataset": dataset, "worlds": worlds, "model": model, "baseline": baseline})


def model_paths(params: Params, model, baseline) -> dict[str, str]:
    """planner → model file of the learned planners."""
    return {"learned": os.fspath(model), "learned-noopt": os.fspath(baseline)}


def run_closed_loop(params: Params, worlds, model, baseline, test_worlds: list[str], out: Path, *, workers: int,
                    scheduler: str | None, quiet: bool, latency: dict[str, dict] | None = None) -> Path:
    """The closed loop into ``out/rollouts.h5``; ``latency``: the calibration record (planner →
    {latency_fixed_ms, …}) whose figures the episodes fly with ``bench.latency = fixed``."""
    from e2eplan.bench.closed_loop import episode_tasks, run_episode_task
    from e2eplan.bench.io import write_rollouts
    from e2eplan.parallel import run_shards

    latency = latency or {}
    tasks = episode_tasks(params, os.fspath(worlds), test_worlds, model_paths(params, model, baseline),
                          {p: float(r["latency_fixed_ms"]) for p, r in latency.items()})
    episodes = run_shards(run_episode_task, tasks, workers=workers, scheduler=scheduler, description="bench episodes",
                          unit="episodes", quiet=quiet)
    return write_rollouts(out / ROLLOUTS, episodes, body_radius=params.sim.quadrotor.body_radius,
                          config=stage_config(params, "common", "record_experts", "sim", "bench"),
                          inputs={"worlds": worlds, "model": model, "baseline": baseline}, latency_calibration=latency)


def main(params: Params, worlds, dataset, primitives, model, baseline, out, *, workers: int = 1,
         scheduler: str | None = None, quiet: bool = False) -> Path:
    """Run the whole benchmark into the folder ``out`` (atomically); returns the path of metrics.json."""
    from e2eplan.bench.outdir import atomic_folder, check_out_folder
    from e2eplan.sim.stage import quiet_pybullet

    quiet_pybullet()  # PyBullet's banner silenced, so that an error is the only line on stderr

    out = check_out_folder(out, {"--worlds": worlds, "--dataset": dataset, "--primitives": primitives,
                                 "--model": model, "--baseline": baseline}, OUTPUTS)
    inputs = check_bench_inputs(params, worlds, dataset, primitives, model, baseline)
    with atomic_folder(out) as tmp:
        build(params, worlds, dataset, model, baseline, inputs, tmp, workers=workers, scheduler=scheduler, quiet=quiet)
    return out / METRICS


def build(params: Params, worlds, dataset, model, baseline, inputs: Inputs, out: Path, *, workers: int,
          scheduler: str | None, quiet: bool) -> Path:
    """Every file of the bench into the (new, empty) folder ``out``."""
    from e2eplan.bench import metrics as M
    from e2eplan.bench.calibrate import calibrate_latency
    from e2eplan.bench.io import read_latency_calibration, read_predictions, read_rollouts
    from e2eplan.bench.plot import save_plots
    from e2eplan.bench.report import write_report

    t0 = time.perf_counter()
    pred_path = write_ablation(params, worlds, dataset, model, baseline, inputs.test_rows, out)
    t1 = time.perf_counter()
    latency = {}
    if params.bench.latency == "fixed" and params.bench.episodes_per_world:
        latency = calibrate_latency(params, worlds, dataset, inputs.test_rows, model_paths(params, model, baseline))
    t2 = time.perf_counter()
    roll_path = run_closed_loop(params, worlds, model, baseline, inputs.test_worlds, out, workers=workers,
                                scheduler=scheduler, quiet=quiet, latency=latency)
    t3 = time.perf_counter()
    pred, episodes = read_predictions(pred_path), read_rollouts(roll_path)
    metrics = M.all_metrics(pred, episodes, params.bench.leave_tol, read_latency_calibration(roll_path))
    (out / METRICS).write_text(json.dumps(metrics, indent=2, sort_keys=False) + "\n")
    run = {"workers": workers, "scheduler": scheduler, "ablation_s": t1 - t0, "calibration_s": t2 - t1,
           "closed_loop_s": t3 - t2, "load": os.getloadavg()[0] if hasattr(os, "getloadavg") else None,
           "test_worlds": inputs.test_worlds}
    save_plots(episodes, worlds, out, params, metrics["speed_sweep"])
    write_report(out / REPORT, metrics, episodes, params, run)
    return out / METRICS


STAGE = Stage(
    name="bench",
    help="The paper's two tables: the ablation on the test split and the closed loop on the test worlds.",
    inputs=(WORLDS,
            Input("--dataset", "e2eplan/dataset", "Depth dataset (schema e2eplan/dataset): the ablation runs on its test split.",
                  "dataset.h5"),
            PRIMITIVES,
            Input("--model", "e2eplan/model", "The joint (w/ Opt.) model: planner 'learned'.", "model.h5"),
            Input("--baseline", "e2eplan/model", "The imitation (w/o Opt.) model: planner 'learned-noopt'.", "model-imitation.h5")),
    output=Output(None, "bench", "Output folder: metrics.json, report.md, predictions.h5, rollouts.h5, PNG plots."),
    sections=("common", "record_experts", "sim", "bench"),
    main=main,
    sharded=True,
)
