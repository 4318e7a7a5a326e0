"""The ``e2eplan`` command line: one thin command per stage (DESIGN §12).

Every error is one line on stderr: exit 2 for a usage error, 1 for anything else; a traceback
only with ``--debug``. Each stage command resolves its configuration (preset < params file <
``--set``) and calls the stage's ``main``.
"""

from __future__ import annotations

import json
import os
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
SchedulerOpt = Annotated[
    Optional[str],
    typer.Option("--scheduler", help="Dask scheduler address (tcp://host:port): run the shards on that cluster instead."),
]
DebugOpt = Annotated[bool, typer.Option("--debug", help="Show the full traceback on errors.")]
QuietOpt = Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar.")]


def _params(preset: str | None, params: Path | None, overrides: list[str] | None):
    from e2eplan.config import load_params

    return load_params(preset=preset, params_file=params, overrides=overrides or [])


def _done(path: Path) -> None:
    typer.echo(f"wrote {path}", err=True)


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
    path = stage.main(p, out, workers=workers, scheduler=scheduler, quiet=quiet)
    if png is not None:
        from e2eplan.world.io import read_worlds
        from e2eplan.world.plot import save_world_png

        rec = read_worlds(path)[0]
        save_world_png(rec.world, png, title=f"{rec.name} ({rec.split})")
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
    _done(stage.main(p, _input(worlds, "--worlds"), out, workers=workers, scheduler=scheduler, quiet=quiet))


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
    """Cluster the train experts' constraint points (planning frame, end distance normalised) into K primitives."""
    from e2eplan.primitives import stage

    p = _params(preset, params, set_)
    path = stage.main(p, _input(experts, "--experts"), out, quiet=quiet)
    if png is not None:
        from e2eplan.primitives.plot import save_library_png

        save_library_png(path, png)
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
    path = stage.main(
        p, _input(worlds, "--worlds"), _input(experts, "--experts"), _input(primitives, "--primitives"), out,
        workers=workers, scheduler=scheduler, quiet=quiet,
    )
    if png is not None:
        from e2eplan.render.preview import save_depth_preview

        save_depth_preview(path, worlds, png)
    _done(path)


@app.command("train")
def train(
    dataset: Annotated[Path, typer.Option("--dataset", help="Depth dataset from render-dataset (schema e2eplan/dataset).")] = Path("dataset.h5"),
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
    if init is not None:
        _input(init, "--init")
    from e2eplan.train import stage

    path = stage.main(p, _input(dataset, "--dataset"), _input(primitives, "--primitives"), _input(worlds, "--worlds"), mode_, out,
                      init=init, live=live, device=device, quiet=quiet)
    if os.environ.get("RANK", "0") != "0":
        return
    if png is not None:
        from e2eplan.train.plot import save_history_png

        save_history_png(path, png)
    _done(path)


# ----------------------------------------------------------------------------- tools


@app.command("inspect")
def inspect_(
    file: Annotated[Path, typer.Argument(help="Any e2eplan artifact (.h5).")],
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object (schema, provenance, datasets, summary, valid, problems).")] = False,
    png: Annotated[
        Optional[Path], typer.Option("--png", help="Write a picture: worlds (top view), experts (trajectories over the world), primitives (the library), dataset (depth images and the camera's view), model (training history).")
    ] = None,
    world: Annotated[Optional[str], typer.Option("--world", help="With --png on a worlds file: which world (default: the first).")] = None,
    debug: DebugOpt = False,
) -> None:
    """Show an artifact's schema, provenance and summary, and validate it (exit 1 when invalid)."""
    from e2eplan.artifacts import describe_file

    _register_all_schemas()
    info = describe_file(file)
    if as_json:
        typer.echo(json.dumps(info, indent=2, sort_keys=False, default=_json_default))
    else:
        _print_info(info)
    if png is not None:
        _inspect_png(file, info, png, world)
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


def _inspect_png(file: Path, info: dict, png: Path, world: str | None) -> None:
    schema = info["schema"]
    if schema == "e2eplan/worlds":
        from e2eplan.world.io import read_worlds
        from e2eplan.world.plot import save_world_png

        records = read_worlds(file)
        rec = records[0] if world is None else next((r for r in records if r.name == world), None)
        if rec is None:
            raise E2eplanError(f"{file}: no world named {world!r} (first: {records[0].name})")
        save_world_png(rec.world, png, title=f"{rec.name} ({rec.split})")
    elif schema == "e2eplan/primitives":
        from e2eplan.primitives.plot import save_library_png

        save_library_png(file, png)
    elif schema == "e2eplan/experts":
        from e2eplan.expert.plot import save_experts_png

        save_experts_png(file, _worlds_input(file, info), png)
    elif schema == "e2eplan/dataset":
        from e2eplan.render.preview import save_depth_preview

        save_depth_preview(file, _worlds_input(file, info), png)
    elif schema == "e2eplan/model":
        from e2eplan.train.plot import save_history_png

        save_history_png(file, png)
    else:
        raise E2eplanError(f"{file}: no picture for schema {schema}")
    typer.echo(f"wrote {png}", err=True)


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


_SCHEMA_MODULES = ("e2eplan.world.io", "e2eplan.expert.io", "e2eplan.primitives.io", "e2eplan.render.dataset_io", "e2eplan.train.io")


# ----------------------------------------------------------------------------- entry point


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def main(argv: list[str] | None = None) -> int:
    """Console entry point: run the app, turn every error into one line and an exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv or os.environ.get("E2EPLAN_DEBUG") == "1"
    command = typer.main.get_command(app)
    try:
        result = command.main(args=argv, prog_name="e2eplan", standalone_mode=False)
        return int(result or 0)
    except _Exit as exc:
        return int(exc.exit_code)
    except _Abort:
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
        typer.echo("e2eplan: interrupted; no artifact was written under the final name", err=True)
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
