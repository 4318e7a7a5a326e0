"""Stage train: ``main(params, dataset, primitives, worlds, mode, out, init=None)`` writes model.h5.

1. Check that dataset, primitives and worlds belong together (K, Nλ, content hashes, splits).
2. Build the network (or read ``init``: its architecture and weights; joint mode starts from the
   imitation model this way), seeded; choose the primitives it may use (``train.unseen``).
3. Train the mode's epochs (DDP when started by torchrun), validating after every epoch; keep the
   state with the lowest validation loss.
4. Evaluate the kept state on all val samples and on the seen-primitive ones; write model.h5
   (rank 0) and the training curves (DVCLive layout, ``live``).
"""

from __future__ import annotations

import copy
import logging
import os
import shutil
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Optional

import numpy as np

from e2eplan.configlib import stage_config
from e2eplan.errors import ArtifactError, ConfigError
from e2eplan.model.config import Architecture, InputNorm
from e2eplan.primitives.io import read_primitives
from e2eplan.primitives.stage import PRIMITIVES
from e2eplan.registry import Input, Option, Output, Picture, Stage
from e2eplan.train.config import Mode, TrainConfig, Unseen
from e2eplan.world.stage import WORLDS

if TYPE_CHECKING:  # the Params aggregate sits on top (it imports every stage's config)
    from e2eplan.config import Params
    from e2eplan.model.network import PlannerNet
    from e2eplan.train import data as tdata

log = logging.getLogger(__name__)


def inference_options():
    """Solver options of validation and of the planner (:func:`e2eplan.model.planner.inference_options`)."""
    from e2eplan.model.planner import inference_options as opts

    return opts()


def dataset_paths(dataset) -> list:
    """``--dataset`` as a list of paths: one path, or several (trained on as one set, in order)."""
    return [dataset] if isinstance(dataset, (str, os.PathLike)) else list(dataset)


def dataset_inputs(datasets: list) -> dict:
    """Provenance names of the datasets: ``dataset`` for the first (as a single-dataset run
    records it), ``dataset_2``, ``dataset_3``, … for the others."""
    return {("dataset" if i == 0 else f"dataset_{i + 1}"): d for i, d in enumerate(datasets)}


def default_live_dir(out: str | os.PathLike) -> Path:
    """Where the curves of ``out`` go by default: ``<out without suffix>_live/`` beside it."""
    out = Path(out)
    return out.with_name(out.stem + "_live")


def build_architecture(params: Params, k: int, n_points: int) -> Architecture:
    """The architecture of a new network for this configuration and library."""
    c = params.common
    norm = InputNorm(near=c.camera.near, far=c.camera.far, velocity=c.limits.v_max, acceleration=c.limits.a_max, horizon=c.horizon)
    return Architecture(network=params.train.network, norm=norm, k=k, n_points=n_points, height=c.camera.height, width=c.camera.width)


def _check_init(net: PlannerNet, init: Path, k: int, n_points: int, camera, primitives: np.ndarray, library) -> None:
    from e2eplan.artifacts import require_same_library

    a = net.arch
    for what, want, have in (("K", k, a.k), ("Nλ", n_points, a.n_points), ("image height", camera.height, a.height), ("image width", camera.width, a.width)):
        if want != have:
            raise ArtifactError(f"{init}: incompatible {what}: the dataset has {want}, the --init model {have}")
    require_same_library(init, "the --init model", net.primitives.numpy(), library, primitives)


def main(params: Params, dataset, primitives, worlds, mode: Mode | str, out: str | os.PathLike, *,
         live: str | os.PathLike | None = None, **kwargs) -> Path:
    """Train one mode and write the model to ``out`` (rank 0 under DDP; ``init``, ``device``, ``quiet``
    as :func:`_train`). Returns ``out``.

    Rank 0 holds ``<out>.lock`` and ``<live>.lock`` (:func:`e2eplan.lock.output_lock`) while it runs:
    a second run on the same output is refused (BusyError, exit 2), so two runs never interleave
    their curves. A run that fails leaves no curves folder without curves."""
    if os.environ.get("RANK", "0") != "0":
        return _train(params, dataset, primitives, worlds, mode, out, live=live, **kwargs)
    from e2eplan.lock import output_lock

    live_dir = Path(live) if live is not None else default_live_dir(out)
    with output_lock(out), output_lock(live_dir, option="--live"):
        try:
            return _train(params, dataset, primitives, worlds, mode, out, live=live, **kwargs)
        except BaseException:
            if live_dir.is_dir() and not any(live_dir.rglob("*.tsv")):
                shutil.rmtree(live_dir, ignore_errors=True)
            raise


def _train(params: Params, dataset: str | os.PathLike, primitives: str | os.PathLike, worlds: str | os.PathLike, mode: Mode | str,
           out: str | os.PathLike, *, init: str | os.PathLike | None = None, live: str | os.PathLike | None = None,
           device: str | None = None, quiet: bool = False) -> Path:
    """The training run behind :func:`main` (no lock; torch is imported here, not with the stage's declaration)."""
    import torch

    from e2eplan.model.network import PlannerNet
    from e2eplan.train import data as tdata
    from e2eplan.train.checkpoint import load_network, write_model
    from e2eplan.train.live import LiveLog
    from e2eplan.train.loop import Objective, Trainer, distributed_context, evaluate

    mode = Mode(mode)
    cfg: TrainConfig = params.train
    common = params.common
    out = Path(out)
    lib = read_primitives(primitives)
    datasets = dataset_paths(dataset)
    tdata.check_datasets(datasets, lib, worlds, pieces=common.pieces, lam=common.lam, horizon=common.horizon)
    ctx = distributed_context(device)
    torch.manual_seed(cfg.seed)
    mask = tdata.primitive_mask(lib, common.camera, cfg.unseen_policy, cfg.fov_margin_deg, cfg.min_primitive_count)
    if init is not None:
        net, _ = load_network(init)
        _check_init(net, Path(init), lib.k, lib.n_points, common.camera, lib.primitives, primitives)
        net.primitive_mask.copy_(torch.as_tensor(mask))
        net.train()
    else:
        net = PlannerNet(build_architecture(params, lib.k, lib.n_points), lib.primitives, mask)
    net = net.to(ctx.device)
    ds, world_list = tdata.read_inputs(datasets, worlds)
    if ds.camera.height != net.arch.height or ds.camera.width != net.arch.width:
        raise ArtifactError(f"{datasets[0]}: images are {ds.camera.height}x{ds.camera.width}, the network expects {net.arch.height}x{net.arch.width}")
    nc = net.arch.network
    radius = tdata.region_radius(lib.primitives, nc.max_offset, nc.h_max, common.drone_radius)
    keep = mask if cfg.unseen_policy is Unseen.DROP else None
    train = tdata.load_split(ds, "train", world_list, radius, keep)
    val = tdata.load_split(ds, "val", world_list, radius, keep)
    if len(train) == 0 or len(val) == 0:
        raise ArtifactError(f"{', '.join(str(d) for d in datasets)}: no train or val samples left after dropping unseen primitives")

    layer = None
    if mode is Mode.JOINT:
        from e2eplan.opt.layer import CubeTrajectoryLayer

        layer = CubeTrajectoryLayer(pieces=common.pieces, lam=common.lam, limits=common.limits, rho=common.rho,
                                    polish_steps=cfg.layer_polish_steps, retry_iterations=cfg.layer_retry_iterations)
    objective = Objective(mode, cfg, common.drone_radius, common.rho, layer, half_bounds=(nc.h_min, nc.h_max))
    trainer = Trainer(net, mode, cfg, objective, ctx)
    options = inference_options()
    ev = dict(batch=cfg.eval_batch, drone_radius=common.drone_radius, limits=common.limits, rho=common.rho, pieces=common.pieces, options=options)
    live_log = LiveLog(live if live is not None else default_live_dir(out)) if ctx.main else None
    schedule = trainer.schedule
    if ctx.main and not quiet:
        print(f"train --mode {mode.value}: {len(train)} train / {len(val)} val samples, {int(mask.sum())} of {lib.k} primitives, "
              f"{schedule.epochs} epochs of batch {schedule.batch}, {ctx.world} process(es) on {ctx.device}", file=sys.stderr)

    from e2eplan.parallel import progress_bar

    history: list[dict] = []
    best, best_loss, best_epoch = copy.deepcopy(net.state_dict()), float("inf"), -1
    with progress_bar("samples", disable=quiet or not ctx.main) as bar:
        for epoch in range(schedule.epochs):
            lr = trainer.opt.param_groups[0]["lr"]
            task = bar.add_task(f"{mode.value} epoch {epoch + 1}/{schedule.epochs}", total=None, rate="")

            def on_step(i, n, loss, rate, task=task):
                bar.update(task, completed=i, total=n, rate=f"loss {loss:.4g}  {rate:.0f} samples/s")

            train_m, rate = trainer.train_epoch(train, epoch, on_step)
            val_m = evaluate(net, val, objective, ctx, **ev)
            history.append({"epoch": epoch, "lr": lr, "train": train_m, "val": val_m})
            if live_log is not None:
                live_log.log(epoch, "train", {**train_m, "samples_per_s": rate})
                live_log.log(epoch, "val", val_m)
            if ctx.main and not quiet:
                bar.console.print(f"epoch {epoch + 1}: train loss {train_m['loss']:.4g}  val loss {val_m['loss']:.4g}  top1 {val_m['top1']:.3f}  "
                                  f"centre err {val_m['center_error']:.3f} m  safe {val_m['safe']:.3f}  energy {val_m['energy']:.3g}  {rate:.0f} samples/s")
            if val_m["loss"] < best_loss:
                best, best_loss, best_epoch = copy.deepcopy(net.state_dict()), val_m["loss"], epoch
    net.load_state_dict(best)
    val_all = tdata.load_split(ds, "val", world_list, radius, None)
    final = {"val_all": evaluate(net, val_all, objective, ctx, **ev)}
    seen = mask[ds.label_primitive[val_all.rows]]
    if seen.all():
        final["val_seen"] = final["val_all"]
    else:
        final["val_seen"] = evaluate(net, _subset(val_all, np.flatnonzero(seen)), objective, ctx, **ev) if seen.any() else {}
    if ctx.main:
        if live_log is not None:
            live_log.log(schedule.epochs, "final_val_all", final["val_all"])
        inputs = {**dataset_inputs(datasets), "primitives": primitives, "worlds": worlds}
        if init is not None:
            inputs["init"] = init
        write_model(out, net.cpu(), mode=mode.value, history=history, best_epoch=best_epoch, final=final,
                    config={**stage_config(params, "common", "train"), "mode": mode.value}, inputs=inputs)
    if ctx.distributed:
        torch.distributed.barrier()
    return out


def _subset(s: tdata.SampleSet, idx: np.ndarray) -> tdata.SampleSet:
    """The rows ``idx`` of a sample set (same types)."""
    import torch

    from e2eplan.train import data as tdata

    t = torch.as_tensor(idx, dtype=torch.long)
    return tdata.SampleSet(
        rows=s.rows[idx], depth_mm=s.depth_mm[t], velocity=s.velocity[t], acceleration=s.acceleration[t], goal=s.goal[t],
        label_primitive=s.label_primitive[t], label_points=s.label_points[t], z_start=s.z_start[t],
        obstacles=tuple(o[t] for o in s.obstacles), local_worlds=[s.local_worlds[i] for i in idx], depth_scale=s.depth_scale,
    )


# --------------------------------------------------------------------------- the command


def check_device(value: str | None) -> str | None:
    """``--device``: a torch device this machine has (cpu, cuda, cuda:N, mps), refused up front (exit 2)."""
    if value is None:
        return None
    import torch

    try:
        dev = torch.device(value)
    except (RuntimeError, TypeError, ValueError):
        raise ConfigError(f"--device {value}: not a torch device (cpu, cuda, cuda:N)") from None
    if dev.type == "cuda":
        n = torch.cuda.device_count() if torch.cuda.is_available() else 0
        if n == 0:
            raise ConfigError(f"--device {value}: CUDA is not available on this machine (use --device cpu)")
        if dev.index is not None and dev.index >= n:
            raise ConfigError(f"--device {value}: this machine has CUDA devices 0..{n - 1}")
    elif dev.type == "mps" and not torch.backends.mps.is_available():
        raise ConfigError(f"--device {value}: MPS is not available on this machine (use --device cpu)")
    elif dev.type not in ("cpu", "cuda", "mps"):
        raise ConfigError(f"--device {value}: training runs on cpu, cuda or mps")
    return value


def _mode(value: str) -> Mode:
    try:
        return Mode(value)
    except ValueError:
        raise ConfigError(f"--mode must be imitation or joint, got {value!r}") from None


def _check(params: Params, v: dict, inputs: list) -> None:
    """``--mode``, the curves folder (``--live``: not a file, holding no input nor ``--out``, and when
    it exists nothing but curves, since it is replaced) and ``--device``, before any work."""
    from e2eplan.outputs import check_output_dir

    _mode(v["mode"])
    out = v["out"]
    check_output_dir(default_live_dir(out) if v["live"] is None else v["live"], option="--live", inputs=[*inputs, out],
                     owned=("plots", "metrics.json"))
    check_device(v["device"])


def _run(params: Params, v: dict) -> Path | None:
    path = main(params, v["dataset"], v["primitives"], v["worlds"], _mode(v["mode"]), v["out"], init=v["init"], live=v["live"],
                device=v["device"], quiet=v["quiet"])
    return path if os.environ.get("RANK", "0") == "0" else None  # the other DDP ranks write nothing


def picture(file: Path, info: dict):
    """The training history (losses and validation figures per epoch)."""
    from e2eplan.train.plot import save_history_png

    return lambda png: save_history_png(file, png)


STAGE = Stage(
    name="train",
    help="Train the planner network (imitation or joint); under torchrun, DDP over the processes.",
    inputs=(Input("--dataset", "e2eplan/dataset", "Depth dataset from render-dataset or aggregate (schema e2eplan/dataset; repeatable: "
                  "trained on together, same camera, K, Nλ and primitives; default dataset.h5).", "dataset.h5", repeat=True),
            PRIMITIVES, WORLDS,
            Input("--init", "e2eplan/model", "Start from this model (schema e2eplan/model); joint mode starts from the imitation model.")),
    output=Output("e2eplan/model", "model.h5", "Output model (schema e2eplan/model)."),
    sections=("common", "train"),
    main=main,
    picture=Picture(picture, help="Also plot the training history."),
    options=(
        Option("--mode", str, "imitation", "imitation (w/o Opt.: CE, L1 to the expert, safety, large cubes) or joint (w/ Opt.: "
               "energy + rho*sum T through the optimisation layer, safety)."),
        Option("--live", Optional[Path], None, "Folder of the training curves (DVCLive layout; default: <out stem>_live beside --out)."),
        Option("--device", Optional[str], None, "torch device (default: cuda when present, else cpu)."),
    ),
    run=_run,
    check=_check,
)
