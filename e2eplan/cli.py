"""The ``e2eplan`` command line: one thin command per stage (DESIGN §12).

Every error is one line on stderr: exit 2 for a usage error, 1 for anything else; a traceback
only with ``--debug``. SIGINT and SIGTERM stop a stage the same way (exit 130 or 143, one line,
no artifact under the final name, the worker pool torn down). Each stage command resolves its
configuration (preset < params file < ``--set``), checks its paths before any work and calls
the stage's ``main``:

- ``_params(preset, params, set_)``: the resolved configuration (range errors name the key, exit 2);
- ``_input(path, "--worlds")``: refuse a missing input;
- ``_output(out, inputs)``: refuse an ``--out`` that is a directory, one of the inputs or not
  writable (and ``_output(png, [*inputs, out], option="--png")`` for a picture), before the work;
- ``_picture(path, draw)``: draw a picture after the artifact; if that fails the artifact stays
  (it is complete) and the error says so;
- ``_done(path)``: the "wrote PATH" line.
"""

from __future__ import annotations

import json
import os
import signal
import sys
from pathlib import Path
from typing import Annotated, Optional

import typer

try:  # recent typer vendors its own click; Exit and Abort live in typer.exceptions
    from typer._click import exceptions as _cx
except ImportError:  # pragma: no cover - older typer uses click itself
    from click import exceptions as _cx
_Exit = getattr(typer, "Exit", None) or getattr(_cx, "Exit")
_Abort = getattr(typer, "Abort", None) or getattr(_cx, "Abort")

from e2eplan import __version__
from e2eplan.errors import ConfigError, E2eplanError

app = typer.Typer(
    name="e2eplan",
    help="Learned, map-free quadrotor planning with an embedded MINCO optimizer: the data pipeline, "
    "training and benchmark. Run a stage with --preset tiny|default|paper or --params FILE, "
    "override keys with --set section.key=value; `e2eplan params` lists every key.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    context_settings={"help_option_names": ["-h", "--help"]},
)

# ----------------------------------------------------------------------------- shared options

PresetOpt = Annotated[
    Optional[str],
    typer.Option("--preset", help="Named base configuration shipped in pipelines/: tiny, default or paper."),
]
ParamsOpt = Annotated[
    Optional[Path],
    typer.Option(
        "--params",
        help="Params YAML file (one section per stage). Overrides the preset key by key. "
        "Without --preset and --params, ./params.yaml is used if present, else built-in defaults.",
    ),
]
SetOpt = Annotated[
    Optional[list[str]],
    typer.Option("--set", help="Override one key, e.g. --set gen_worlds.count=20 (repeatable; highest precedence)."),
]
WorkersOpt = Annotated[
    int, typer.Option("--workers", min=1, help="Local worker processes (spawn pool); the result does not depend on it.")
]
def _scheduler_address(value: str | None) -> str | None:
    """``--scheduler``: a Dask address (tcp://host:port; tls, ucx, ws, wss, inproc), refused up front (exit 2)."""
    import re

    if value is None:
        return None
    m = re.fullmatch(r"(?:tcp|tls|ucx|ws|wss)://(?:\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+)(?::(\d{1,5}))?/?|inproc://\S+", value)
    if m is None or (m.group(1) is not None and not 0 < int(m.group(1)) < 65536):
        raise typer.BadParameter(f"{value!r} is not a Dask scheduler address (tcp://host:port)")
    return value


SchedulerOpt = Annotated[
    Optional[str],
    typer.Option("--scheduler", callback=_scheduler_address, help="Dask scheduler address (tcp://host:port): run the shards on that cluster instead."),
]
DebugOpt = Annotated[bool, typer.Option("--debug", help="Show the full traceback on errors.")]
QuietOpt = Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar.")]


def _params(preset: str | None, params: Path | None, overrides: list[str] | None):
    from e2eplan.config import load_params

    return load_params(preset=preset, params_file=params, overrides=overrides or [])


def _done(path: Path) -> None:
    typer.echo(f"wrote {path}", err=True)


def _output(path: Path, inputs=(), *, option: str = "--out") -> Path:
    """An output path, checked before any work: not a directory, not one of ``inputs``, writable."""
    from e2eplan.artifacts import check_output

    return check_output(path, inputs, option=option)


def _device(value: str | None) -> str | None:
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


def _live(live: Path | None, out: Path, inputs) -> Path:
    """The training-curves folder (``--live``, default ``<out stem>_live``), checked before any work:
    not a file, holding no input nor ``--out``, and when it exists nothing but curves (it is replaced)."""
    from e2eplan.artifacts import check_output_dir
    from e2eplan.train.stage import default_live_dir

    return check_output_dir(default_live_dir(out) if live is None else live, option="--live", inputs=[*inputs, out],
                            owned=("plots", "metrics.json"))


def _quiet_pybullet() -> None:
    """Import PyBullet with its build-time banner silenced, so that an error is the only line on stderr."""
    try:
        from e2eplan.render.pybullet_renderer import import_pybullet

        import_pybullet()
    except ImportError:  # pragma: no cover - the simulator's own import names what is missing
        pass


def _picture(artifact: Path, png: Path, draw) -> None:
    """Draw ``png`` (``draw()``) after ``artifact`` was written; the artifact stays if drawing fails."""
    try:
        draw()
    except Exception as exc:
        raise E2eplanError(f"wrote {artifact}, but not the picture {png}: {_one_line(exc)}") from exc


def _version(value: bool) -> None:
    if value:
        typer.echo(f"e2eplan {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: Annotated[
        bool, typer.Option("--version", callback=_version, is_eager=True, help="Print the version and exit.")
    ] = False,
) -> None:
    """The root options (--version); the help shown is the app's."""


# ----------------------------------------------------------------------------- stages


@app.command("gen-worlds")
def gen_worlds(
    out: Annotated[Path, typer.Option("--out", help="Output worlds artifact (HDF5, schema e2eplan/worlds).")] = Path("worlds.h5"),
    preset: PresetOpt = None,
    params: ParamsOpt = None,
    set_: SetOpt = None,
    workers: WorkersOpt = 1,
    scheduler: SchedulerOpt = None,
    png: Annotated[
        Optional[Path], typer.Option("--png", help="Also write a top-down PNG preview of the first world.")
    ] = None,
    debug: DebugOpt = False,
    quiet: QuietOpt = False,
) -> None:
    """Generate seeded random worlds of columns and rings, split into train/val/test."""
    from e2eplan.world import stage

    p = _params(preset, params, set_)
    _output(out)
    if png is not None:
        _output(png, [out], option="--png")
    path = stage.main(p, out, workers=workers, scheduler=scheduler, quiet=quiet)
    if png is not None:
        from e2eplan.world.io import read_worlds
        from e2eplan.world.plot import save_world_png

        def draw() -> None:
            rec = read_worlds(path)[0]
            save_world_png(rec.world, png, title=f"{rec.name} ({rec.split})")

        _picture(path, png, draw)
    _done(path)


def _input(path: Path, what: str) -> Path:
    """An input artifact path; refuse a missing one before any work starts."""
    if not path.exists():
        raise E2eplanError(f"{path}: no such file (the {what} input)")
    return path


WorldsOpt = Annotated[Path, typer.Option("--worlds", help="Worlds artifact from gen-worlds (schema e2eplan/worlds).")]
ExpertsOpt = Annotated[Path, typer.Option("--experts", help="Experts artifact from record-experts (schema e2eplan/experts).")]
PrimitivesOpt = Annotated[Path, typer.Option("--primitives", help="Primitive library from build-primitives (schema e2eplan/primitives).")]


@app.command("record-experts")
def record_experts(
    worlds: WorldsOpt = Path("worlds.h5"),
    out: Annotated[Path, typer.Option("--out", help="Output experts artifact (schema e2eplan/experts).")] = Path("experts.h5"),
    preset: PresetOpt = None,
    params: ParamsOpt = None,
    set_: SetOpt = None,
    workers: WorkersOpt = 1,
    scheduler: SchedulerOpt = None,
    debug: DebugOpt = False,
    quiet: QuietOpt = False,
) -> None:
    """Fly the classical corridor planner (grid search, boxes, MINCO) receding-horizon and record verified trajectories."""
    from e2eplan.expert import stage

    p = _params(preset, params, set_)
    _output(out, [_input(worlds, "--worlds")])
    _done(stage.main(p, worlds, out, workers=workers, scheduler=scheduler, quiet=quiet))


@app.command("build-primitives")
def build_primitives(
    experts: ExpertsOpt = Path("experts.h5"),
    out: Annotated[Path, typer.Option("--out", help="Output primitive library (schema e2eplan/primitives).")] = Path("primitives.h5"),
    preset: PresetOpt = None,
    params: ParamsOpt = None,
    set_: SetOpt = None,
    png: Annotated[Optional[Path], typer.Option("--png", help="Also draw the library (top and side views, coloured by count).")] = None,
    debug: DebugOpt = False,
    quiet: QuietOpt = False,
) -> None:
    """Cluster the train experts' constraint points (planning frame, end distance normalised) into K primitives.

    One in-process k-means (seconds at the default scale): no --workers or --scheduler."""
    from e2eplan.primitives import stage

    p = _params(preset, params, set_)
    _output(out, [_input(experts, "--experts")])
    if png is not None:
        _output(png, [experts, out], option="--png")
    path = stage.main(p, experts, out, quiet=quiet)
    if png is not None:
        from e2eplan.primitives.plot import save_library_png

        _picture(path, png, lambda: save_library_png(path, png))
    _done(path)


@app.command("render-dataset")
def render_dataset(
    worlds: WorldsOpt = Path("worlds.h5"),
    experts: ExpertsOpt = Path("experts.h5"),
    primitives: PrimitivesOpt = Path("primitives.h5"),
    out: Annotated[Path, typer.Option("--out", help="Output depth dataset (schema e2eplan/dataset).")] = Path("dataset.h5"),
    preset: PresetOpt = None,
    params: ParamsOpt = None,
    set_: SetOpt = None,
    workers: WorkersOpt = 1,
    scheduler: SchedulerOpt = None,
    png: Annotated[Optional[Path], typer.Option("--png", help="Also write a preview: depth images beside a top view with the camera's field of view.")] = None,
    debug: DebugOpt = False,
    quiet: QuietOpt = False,
) -> None:
    """Render the depth image at the start of every expert trajectory, with the network's inputs and labels."""
    from e2eplan.render import stage

    p = _params(preset, params, set_)
    inputs = [_input(worlds, "--worlds"), _input(experts, "--experts"), _input(primitives, "--primitives")]
    _output(out, inputs)
    if png is not None:
        _output(png, [*inputs, out], option="--png")
    path = stage.main(p, worlds, experts, primitives, out, workers=workers, scheduler=scheduler, quiet=quiet)
    if png is not None:
        from e2eplan.render.preview import save_depth_preview

        _picture(path, png, lambda: save_depth_preview(path, worlds, png))
    _done(path)


@app.command("aggregate")
def aggregate(
    worlds: WorldsOpt = Path("worlds.h5"),
    model: Annotated[Path, typer.Option("--model", help="The model to fly (schema e2eplan/model; a joint model for aggregate.planner 'learned').")] = Path("model.h5"),
    primitives: PrimitivesOpt = Path("primitives.h5"),
    out: Annotated[Path, typer.Option("--out", help="Output dataset of the round (schema e2eplan/dataset, all train).")] = Path("dataset-agg-1.h5"),
    round_: Annotated[int, typer.Option("--round", min=1, help="DAgger round (1..aggregate.rounds): seeds the round's episodes.")] = 1,
    world: Annotated[Optional[list[str]], typer.Option("--world", help="Fly only this train world (repeatable; default: every train world). Val and test worlds are refused.")] = None,
    preset: PresetOpt = None,
    params: ParamsOpt = None,
    set_: SetOpt = None,
    workers: WorkersOpt = 1,
    scheduler: SchedulerOpt = None,
    debug: DebugOpt = False,
    quiet: QuietOpt = False,
) -> None:
    """One DAgger round: fly the learned model on the train worlds, label each replanning state by the expert, render it."""
    from e2eplan.aggregate import stage

    p = _params(preset, params, set_)
    inputs = [_input(worlds, "--worlds"), _input(model, "--model"), _input(primitives, "--primitives")]
    _output(out, inputs)
    _done(stage.main(p, worlds, model, primitives, out, round_=round_, world_names=tuple(world or ()), workers=workers,
                     scheduler=scheduler, quiet=quiet))


@app.command("fly")
def fly_(
    worlds: WorldsOpt = Path("worlds.h5"),
    world: Annotated[str, typer.Option("--world", help="The world to fly in, by name (e.g. world_0007) or index (0, 1, ...).")] = ...,
    planner: Annotated[str, typer.Option("--planner", help="classical, learned or learned-noopt.")] = "classical",
    seed: Annotated[int, typer.Option("--seed", min=0, max=2**63 - 1, help="Episode seed: picks the start edge, start and goal (and camera noise).")] = 0,
    out: Annotated[Path, typer.Option("--out", help="Output rollout (schema e2eplan/rollout).")] = Path("flight.h5"),
    model: Annotated[Optional[Path], typer.Option("--model", help="Model artifact for the learned planners.")] = None,
    png: Annotated[Optional[Path], typer.Option("--png", help="Also draw the flown path over the world's top view.")] = None,
    latency: Annotated[Optional[str], typer.Option("--latency", help="How plan latency enters the loop: none, fixed (--latency-ms, deterministic) or measured (wall clock). Default: sim.latency.")] = None,
    latency_ms: Annotated[Optional[float], typer.Option("--latency-ms", help="The fixed latency (ms; the first call's prediction for measured). Default: sim.latency_ms.")] = None,
    preset: PresetOpt = None,
    params: ParamsOpt = None,
    set_: SetOpt = None,
    debug: DebugOpt = False,
    quiet: QuietOpt = False,
) -> None:
    """Fly one closed-loop episode (PyBullet quadrotor, depth camera, receding-horizon planner) across a world."""
    _quiet_pybullet()
    from e2eplan.sim import stage

    p = stage.with_latency(_params(preset, params, set_), latency, latency_ms)
    inputs = [_input(worlds, "--worlds")] + ([] if model is None else [_input(model, "--model")])
    _output(out, inputs)
    if png is not None:
        _output(png, [*inputs, out], option="--png")
    world = _world_name(worlds, world)
    path = stage.main(p, inputs[0], world, planner, seed, out, model=model, png=png)
    if png is not None:
        _done(png)
    _done(path)


@app.command("train")
def train(
    dataset: Annotated[Optional[list[Path]], typer.Option("--dataset", help="Depth dataset from render-dataset or aggregate (schema e2eplan/dataset; repeatable: trained on together, same camera, K, Nλ and primitives; default dataset.h5).")] = None,
    primitives: PrimitivesOpt = Path("primitives.h5"),
    worlds: WorldsOpt = Path("worlds.h5"),
    mode: Annotated[str, typer.Option("--mode", help="imitation (w/o Opt.: CE, L1 to the expert, safety, large cubes) or joint (w/ Opt.: energy + rho*sum T through the optimisation layer, safety).")] = "imitation",
    init: Annotated[Optional[Path], typer.Option("--init", help="Start from this model (schema e2eplan/model); joint mode starts from the imitation model.")] = None,
    out: Annotated[Path, typer.Option("--out", help="Output model (schema e2eplan/model).")] = Path("model.h5"),
    live: Annotated[Optional[Path], typer.Option("--live", help="Folder of the training curves (DVCLive layout; default: <out stem>_live beside --out).")] = None,
    device: Annotated[Optional[str], typer.Option("--device", help="torch device (default: cuda when present, else cpu).")] = None,
    preset: PresetOpt = None,
    params: ParamsOpt = None,
    set_: SetOpt = None,
    png: Annotated[Optional[Path], typer.Option("--png", help="Also plot the training history.")] = None,
    debug: DebugOpt = False,
    quiet: QuietOpt = False,
) -> None:
    """Train the planner network (imitation or joint); under torchrun, DDP over the processes."""
    from e2eplan.train.config import Mode

    try:
        mode_ = Mode(mode)
    except ValueError:
        raise ConfigError(f"--mode must be imitation or joint, got {mode!r}") from None
    p = _params(preset, params, set_)
    datasets = [_input(d, "--dataset") for d in (dataset or [Path("dataset.h5")])]
    inputs = [*datasets, _input(primitives, "--primitives"), _input(worlds, "--worlds")]
    if init is not None:
        inputs.append(_input(init, "--init"))
    _output(out, inputs)
    if png is not None:
        _output(png, [*inputs, out], option="--png")
    _live(live, out, inputs)
    _device(device)
    from e2eplan.train import stage

    path = stage.main(p, datasets, primitives, worlds, mode_, out, init=init, live=live, device=device, quiet=quiet)
    if os.environ.get("RANK", "0") != "0":
        return
    if png is not None:
        from e2eplan.train.plot import save_history_png

        save_history_png(path, png)
    _done(path)


@app.command("bench")
def bench(
    worlds: WorldsOpt = Path("worlds.h5"),
    dataset: Annotated[Path, typer.Option("--dataset", help="Depth dataset (schema e2eplan/dataset): the ablation runs on its test split.")] = Path("dataset.h5"),
    primitives: PrimitivesOpt = Path("primitives.h5"),
    model: Annotated[Path, typer.Option("--model", help="The joint (w/ Opt.) model: planner 'learned'.")] = Path("model.h5"),
    baseline: Annotated[Path, typer.Option("--baseline", help="The imitation (w/o Opt.) model: planner 'learned-noopt'.")] = Path("model-imitation.h5"),
    out: Annotated[Path, typer.Option("--out", help="Output folder: metrics.json, report.md, predictions.h5, rollouts.h5, PNG plots.")] = Path("bench"),
    preset: PresetOpt = None,
    params: ParamsOpt = None,
    set_: SetOpt = None,
    workers: WorkersOpt = 1,
    scheduler: SchedulerOpt = None,
    debug: DebugOpt = False,
    quiet: QuietOpt = False,
) -> None:
    """The paper's two tables: the ablation on the test split and the closed loop on the test worlds."""
    from e2eplan.bench import stage

    from e2eplan.artifacts import check_output_dir

    _quiet_pybullet()
    p = _params(preset, params, set_)
    check_output_dir(out)
    path = stage.main(p, _input(worlds, "--worlds"), _input(dataset, "--dataset"), _input(primitives, "--primitives"),
                      _input(model, "--model"), _input(baseline, "--baseline"), out, workers=workers, scheduler=scheduler, quiet=quiet)
    _done(path)


# ----------------------------------------------------------------------------- tools


@app.command("inspect")
def inspect_(
    file: Annotated[Path, typer.Argument(help="Any e2eplan artifact (.h5).")],
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object (schema, provenance, datasets, summary, valid, problems).")] = False,
    png: Annotated[
        Optional[Path], typer.Option("--png", help="Write a picture: worlds (top view), experts (trajectories over the world), primitives (the library), dataset (depth images and the camera's view), rollout (the flown path), model (training history).")
    ] = None,
    world: Annotated[
        Optional[str],
        typer.Option("--world", help="With --png on a worlds or experts file: which world, by index (0, 1, ...) or name (default: the first, or the one with most trajectories)."),
    ] = None,
    sample: Annotated[
        Optional[int],
        typer.Option("--sample", min=0, help="With a dataset file: draw sample N with its labels (the expert's constraint points and cubes projected into the depth image, beside top and side views); implies --png (default name: <file>.sample<N>.png)."),
    ] = None,
    debug: DebugOpt = False,
) -> None:
    """Show an artifact's schema, provenance and summary, and validate it (exit 1 when invalid)."""
    from e2eplan.artifacts import describe_file

    _register_all_schemas()
    if sample is not None and png is None:
        png = file.with_name(f"{file.stem}.sample{sample}.png")
    if png is not None:
        _output(png, [file], option="--png")
    info = describe_file(file)
    picture = _inspect_picture(file, info, world, sample) if png is not None else None  # refuse bad options before printing
    if as_json:
        typer.echo(json.dumps(info, indent=2, sort_keys=False, default=_json_default))
    else:
        _print_info(info)
    if picture is not None:
        picture(png)
        typer.echo(f"wrote {png}", err=True)
    if not info["valid"]:
        raise E2eplanError(f"{file}: invalid: {info['problems'][0]}" + (f" (+{len(info['problems']) - 1} more)" if len(info["problems"]) > 1 else ""))


@app.command("params")
def params_(
    preset: PresetOpt = None,
    params: ParamsOpt = None,
    set_: SetOpt = None,
    as_yaml: Annotated[bool, typer.Option("--yaml", help="Print the resolved configuration as a params YAML file.")] = False,
    debug: DebugOpt = False,
) -> None:
    """List every configuration key with its resolved value and what it means."""
    from e2eplan.config import describe, to_dict

    p = _params(preset, params, set_)
    if as_yaml:
        import yaml

        typer.echo(yaml.safe_dump(to_dict(p), sort_keys=False))
        return
    from rich.console import Console
    from rich.table import Table

    table = Table(show_lines=False, box=None, pad_edge=False)
    table.add_column("key", style="bold")
    table.add_column("value")
    table.add_column("meaning", overflow="fold")
    for key, value, doc in describe(p):
        table.add_row(key, repr(value) if isinstance(value, str) else str(value), doc)
    Console(width=max(120, Console().width)).print(table)


@app.command("export")
def export_(
    model: Annotated[Path, typer.Option("--model", help="Model artifact (schema e2eplan/model), read with every check of the model reader.")] = Path("model.h5"),
    out: Annotated[Path, typer.Option("--out", help="Output ONNX graph (opset 17): depth, velocity, acceleration, goal, k in; primitive, centers, half, logits out.")] = Path("model.onnx"),
    debug: DebugOpt = False,
) -> None:
    """Write the planner network as one ONNX graph (input normalisation, top-k and corridors inside) for ONNX Runtime."""
    from e2eplan.model.onnx import onnx_available, write_onnx

    _output(out, [_input(model, "--model")])
    if not onnx_available():
        raise E2eplanError("export needs the onnx and onnxruntime packages: pip install 'e2eplan[onnx]'")
    from e2eplan.model.io import load_trained

    net, _, _ = load_trained(model)
    worst = write_onnx(net, out)
    typer.echo(f"checked against the torch network in ONNX Runtime: outputs within {worst:.1e} (relative beyond 1)", err=True)
    _done(out)


def _json_default(value):
    import numpy as np

    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, bytes):
        return value.decode(errors="replace")
    return str(value)


def _print_info(info: dict) -> None:
    from rich.console import Console
    from rich.table import Table

    console = Console()
    console.print(f"[bold]{info['path']}[/bold]  schema {info['schema']} v{info['schema_version']}  (e2eplan {info['e2eplan_version']})")
    console.print(f"content_sha256 {info['content_sha256']}")
    for name, rec in (info.get("inputs") or {}).items():
        console.print(f"input {name}: {rec.get('path')}  {str(rec.get('content_sha256'))[:16]}…")
    table = Table("dataset", "shape", "dtype", box=None)
    shown = list(info["datasets"].items())
    for name, ds in shown[:40]:
        table.add_row(name, str(tuple(ds["shape"])), ds["dtype"])
    console.print(table)
    if len(shown) > 40:
        console.print(f"… and {len(shown) - 40} more datasets")
    if info["summary"]:
        console.print_json(json.dumps(info["summary"], default=_json_default))
    console.print("[green]valid[/green]" if info["valid"] else "[red]invalid[/red]: " + "; ".join(info["problems"]))


def _world_name(worlds: Path, world: str) -> str:
    """``fly --world`` as a name of the worlds file: a name, or an index like ``inspect --world``."""
    from e2eplan.world.io import read_worlds

    names = [r.name for r in read_worlds(worlds)]
    return names[_world_index(worlds, names, world)]


def _world_index(file: Path, names: list[str], world: str | None) -> int | None:
    """``--world`` as an index into the sorted world names: a number or a name (None: not given)."""
    if world is None:
        return None
    if world.strip().lstrip("-").isdigit():
        i = int(world)
        if not 0 <= i < len(names):
            raise ConfigError(f"--world {world}: {file} has worlds 0..{len(names) - 1}")
        return i
    if world not in names:
        shown = ", ".join(names[:4]) + (", ..." if len(names) > 4 else "")
        raise ConfigError(f"--world {world!r}: no such world in {file} (names: {shown}; or give an index)")
    return names.index(world)


def _inspect_picture(file: Path, info: dict, world: str | None, sample: int | None):
    """Check the picture options against the artifact; return ``draw(png)`` (raises before any output)."""
    schema = info["schema"]
    if sample is not None and schema != "e2eplan/dataset":
        raise ConfigError(f"--sample: {file} is {schema}, not a dataset")
    if world is not None and schema not in ("e2eplan/worlds", "e2eplan/experts"):
        raise ConfigError(f"--world: {file} is {schema}; --world applies to worlds and experts files")
    if not info["valid"]:
        raise E2eplanError(f"{file}: invalid, no picture: {info['problems'][0]}")
    if schema == "e2eplan/worlds":
        from e2eplan.world.io import read_worlds
        from e2eplan.world.plot import save_world_png

        records = read_worlds(file)
        rec = records[_world_index(file, [r.name for r in records], world) or 0]
        return lambda png: save_world_png(rec.world, png, title=f"{rec.name} ({rec.split})")
    if schema == "e2eplan/primitives":
        from e2eplan.primitives.plot import save_library_png

        return lambda png: save_library_png(file, png)
    if schema == "e2eplan/experts":
        from e2eplan.expert.plot import save_experts_png
        from e2eplan.world.io import read_worlds

        worlds = _worlds_input(file, info)
        index = _world_index(worlds, [r.name for r in read_worlds(worlds)], world)
        return lambda png: save_experts_png(file, worlds, png, world=index)
    if schema == "e2eplan/dataset":
        from e2eplan.render.preview import save_depth_preview, save_sample_png

        worlds = _worlds_input(file, info)
        if sample is None:
            return lambda png: save_depth_preview(file, worlds, png)
        samples = int(info["summary"]["samples"])
        if sample >= samples:
            raise ConfigError(f"--sample {sample}: {file} has samples 0..{samples - 1}")
        return lambda png: save_sample_png(file, worlds, png, sample)
    if schema == "e2eplan/rollout":
        from e2eplan.sim.io import read_rollout
        from e2eplan.sim.plot import save_rollout_png
        from e2eplan.sim.stage import find_world

        rollout = read_rollout(file)
        rec = find_world(_worlds_input(file, info), rollout.world)
        radius = float(((info.get("config") or {}).get("common") or {}).get("drone_radius", 0.0))
        return lambda png: save_rollout_png(rollout, rec.world, png, drone_radius=radius)
    if schema == "e2eplan/model":
        from e2eplan.train.plot import save_history_png

        return lambda png: save_history_png(file, png)
    raise E2eplanError(f"{file}: no picture for schema {schema}")


def _worlds_input(file: Path, info: dict) -> Path:
    """The worlds file an artifact was built from (its recorded input), which its picture needs."""
    worlds = ((info.get("inputs") or {}).get("worlds") or {}).get("path")
    if not worlds or not Path(worlds).exists():
        raise E2eplanError(f"{file}: its worlds input {worlds!r} is not there; the picture needs it")
    return Path(worlds)


def _register_all_schemas() -> None:
    """Import every module that registers a schema, so inspect can validate any artifact."""
    import importlib

    for module in _SCHEMA_MODULES:
        try:
            importlib.import_module(module)
        except ImportError:
            pass


_SCHEMA_MODULES = ("e2eplan.world.io", "e2eplan.expert.io", "e2eplan.primitives.io", "e2eplan.render.dataset_io",
                   "e2eplan.train.io", "e2eplan.sim.io", "e2eplan.bench.io")


# ----------------------------------------------------------------------------- entry point


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


class Stopped(BaseException):
    """Raised in the main thread by SIGINT or SIGTERM (not a KeyboardInterrupt, which click
    would turn into an anonymous abort): unwinds the stage, its writers and its pool."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum


def _raise_stopped(signum: int, frame) -> None:
    raise Stopped(signum)


def _stop_message(signum: int) -> str:
    name = {int(signal.SIGINT): "interrupted", int(signal.SIGTERM): "terminated"}.get(int(signum), f"stopped by signal {signum}")
    return f"e2eplan: {name}; no artifact was written under the final name"


def main(argv: list[str] | None = None) -> int:
    """Console entry point: run the app, turn every error into one line and an exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv or os.environ.get("E2EPLAN_DEBUG") == "1"
    command = typer.main.get_command(app)
    if not argv:  # no command: the help, and success (not a usage error)
        with typer.Context(command, info_name="e2eplan", help_option_names=["-h", "--help"]) as ctx:
            typer.echo(command.get_help(ctx))
        return 0
    previous = {}
    try:
        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, _raise_stopped)
    except ValueError:  # not the main thread: leave the handlers alone
        previous = {}
    try:
        return _dispatch(command, argv, debug)
    except Stopped as exc:
        typer.echo(_stop_message(exc.signum), err=True)
        return 128 + int(exc.signum)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _dispatch(command, argv: list[str], debug: bool) -> int:
    try:
        result = command.main(args=argv, prog_name="e2eplan", standalone_mode=False)
        return int(result or 0)
    except _Exit as exc:
        return int(exc.exit_code)
    except _Abort as exc:
        if isinstance(exc.__cause__, KeyboardInterrupt):
            typer.echo(_stop_message(signal.SIGINT), err=True)
            return 130
        typer.echo("e2eplan: aborted", err=True)
        return 1
    except _cx.UsageError as exc:
        hint = f" (see 'e2eplan {exc.ctx.info_name} --help')" if exc.ctx is not None and exc.ctx.info_name != "e2eplan" else " (see 'e2eplan --help')"
        typer.echo(f"e2eplan: usage error: {_one_line(exc.format_message())}{hint}", err=True)
        return 2
    except _cx.ClickException as exc:
        typer.echo(f"e2eplan: error: {_one_line(exc.format_message())}", err=True)
        return 1
    except ConfigError as exc:
        if debug:
            raise
        typer.echo(f"e2eplan: usage error: {_one_line(exc)}", err=True)
        return 2
    except E2eplanError as exc:
        if debug:
            raise
        typer.echo(f"e2eplan: error: {_one_line(exc)}", err=True)
        return 1
    except KeyboardInterrupt:
        typer.echo(_stop_message(signal.SIGINT), err=True)
        return 130
    except Exception as exc:  # a bug or an unforeseen input: still one line unless --debug
        if debug:
            raise
        typer.echo(f"e2eplan: error: {type(exc).__name__}: {_one_line(exc)} (run with --debug for the traceback)", err=True)
        return 1


def run() -> None:  # pragma: no cover - thin wrapper
    sys.exit(main())


if __name__ == "__main__":  # pragma: no cover
    run()
