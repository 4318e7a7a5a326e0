"""The ``e2eplan`` command line, built from the stage registry (DESIGN §12, :mod:`e2eplan.registry`).

One command per registered stage (its inputs, ``--out`` and own options as the stage declares them,
plus the shared ``--preset``, ``--params``, ``--set``, ``--quiet``, ``--debug``; ``--workers`` and
``--scheduler`` for a sharded stage; ``--png`` for one with a picture), then the tools ``inspect``,
``params`` and ``export``. A stage command: params (preset < params file < ``--set``), a missing
input, a bad ``--out`` or ``--png`` and the stage's own checks refused before any work, the work,
then the picture (the artifact stays when the picture fails: one line, exit 1).

Every error is one line on stderr: exit 2 for a usage error (a bad value, option or path), 1 for
anything else; ``--debug`` (or ``E2EPLAN_DEBUG=1``) prints the traceback above that line, with the
same exit status. SIGINT and SIGTERM stop a stage the same way (exit 130 or 143, one line, no
artifact under the final name, the worker pool torn down).
"""

from __future__ import annotations

import inspect
import json
import os
import re
import signal
import sys
import traceback
from pathlib import Path
from typing import Annotated, Optional

import typer

try:  # recent typer vendors its own click; Exit and Abort live in typer.exceptions
    from typer._click import exceptions as _cx
except ImportError:  # pragma: no cover - older typer uses click itself
    from click import exceptions as _cx
_Exit, _Abort = (getattr(typer, name, None) or getattr(_cx, name) for name in ("Exit", "Abort"))

from e2eplan import __version__
from e2eplan.errors import ConfigError, E2eplanError
from e2eplan.registry import Stage, collect, draw_picture, import_modules, inspect_picture, one_line
from e2eplan.signals import Stopped, stop_message, stop_on_signals

STAGE_MODULES = ("e2eplan.world.stage", "e2eplan.expert.stage", "e2eplan.primitives.stage", "e2eplan.render.stage",
                 "e2eplan.aggregate.stage", "e2eplan.sim.stage", "e2eplan.train.stage", "e2eplan.bench.stage")
"""The stage modules, in pipeline order (each declares ``STAGE``)."""
SCHEMA_MODULES = ("e2eplan.world.io", "e2eplan.expert.io", "e2eplan.primitives.io", "e2eplan.render.dataset_io",
                  "e2eplan.train.io", "e2eplan.sim.io", "e2eplan.bench.io")
"""Every module that registers a schema, so that ``inspect`` validates any artifact."""

app = typer.Typer(name="e2eplan", no_args_is_help=True, add_completion=False, pretty_exceptions_enable=False,
                  context_settings={"help_option_names": ["-h", "--help"]},
                  help="Learned, map-free quadrotor planning with an embedded MINCO optimizer: the data pipeline, training and "
                  "benchmark. Run a stage with --preset tiny|default|paper or --params FILE, override keys with --set "
                  "section.key=value; `e2eplan params` lists every key.")

# ----------------------------------------------------------------------------- shared options


def _scheduler_address(value: str | None) -> str | None:
    """``--scheduler``: a Dask address (tcp://host:port; tls, ucx, ws, wss, inproc), refused up front (exit 2)."""
    if value is None:
        return None
    m = re.fullmatch(r"(?:tcp|tls|ucx|ws|wss)://(?:\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+)(?::(\d{1,5}))?/?|inproc://\S+", value)
    if m is None or (m.group(1) is not None and not 0 < int(m.group(1)) < 65536):
        raise typer.BadParameter(f"{value!r} is not a Dask scheduler address (tcp://host:port)")
    return value


PresetOpt = Annotated[Optional[str], typer.Option("--preset", help="Named base configuration shipped in pipelines/: tiny, default or paper.")]
ParamsOpt = Annotated[Optional[Path], typer.Option(
    "--params", help="Params YAML file (one section per stage). Overrides the preset key by key. "
    "Without --preset and --params, ./params.yaml is used if present, else built-in defaults.")]
SetOpt = Annotated[Optional[list[str]], typer.Option("--set", help="Override one key, e.g. --set gen_worlds.count=20 (repeatable; highest precedence).")]
WorkersOpt = Annotated[int, typer.Option("--workers", min=1, help="Local worker processes (spawn pool); the result does not depend on it.")]
SchedulerOpt = Annotated[Optional[str], typer.Option("--scheduler", callback=_scheduler_address,
                                                     help="Dask scheduler address (tcp://host:port): run the shards on that cluster instead.")]
DebugOpt = Annotated[bool, typer.Option("--debug", help="On an error, print the full traceback above the one-line message (same exit status).")]
QuietOpt = Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar.")]


def _params(preset: str | None, params: Path | None, overrides: list[str] | None):
    from e2eplan.config import load_params

    return load_params(preset=preset, params_file=params, overrides=overrides or [])


def _done(path: Path) -> None:
    typer.echo(f"wrote {path}", err=True)


# ----------------------------------------------------------------------------- stages from the registry


def _parameters(stage: Stage) -> list[inspect.Parameter]:
    """The command's parameters: inputs, ``--out``, the stage's own options, then the shared ones."""
    rows = []
    for i in stage.inputs:
        if i.repeat or i.default is None:  # repeatable ([default] when not given) or optional
            rows.append((i.name, Annotated[Optional[list[Path]] if i.repeat else Optional[Path], typer.Option(i.option, help=i.help)], None))
        else:
            rows.append((i.name, Annotated[Path, typer.Option(i.option, help=i.help)], Path(i.default)))
    rows.append(("out", Annotated[Path, typer.Option("--out", help=stage.output.help)], Path(stage.output.default)))
    rows += [(o.key, Annotated[o.type, typer.Option(o.flag, help=o.help, **o.limits)], o.default) for o in stage.options]
    rows += [("preset", PresetOpt, None), ("params", ParamsOpt, None), ("set_", SetOpt, None)]
    if stage.sharded:
        rows += [("workers", WorkersOpt, 1), ("scheduler", SchedulerOpt, None)]
    if stage.picture is not None and stage.picture.help is not None:
        rows.append(("png", Annotated[Optional[Path], typer.Option("--png", help=stage.picture.help)], None))
    rows += [("debug", DebugOpt, False), ("quiet", QuietOpt, False)]
    return [inspect.Parameter(name, inspect.Parameter.KEYWORD_ONLY, default=d, annotation=a) for name, a, d in rows]


def run_stage(stage: Stage, values: dict) -> None:
    """One stage command: params, the checks before any work, the work, the picture, the "wrote" lines."""
    from e2eplan.outputs import check_input, check_output, check_output_dir

    v = dict(values)
    p = _params(v.pop("preset"), v.pop("params"), v.pop("set_"))
    inputs = []
    for i in stage.inputs:
        if i.repeat:
            v[i.name] = [Path(x) for x in (v[i.name] or [i.default])]
        inputs += [check_input(path, i.option) for path in (v[i.name] if i.repeat else [v[i.name]]) if path is not None]
    out = v["out"]
    check_output_dir(out) if stage.output.folder else check_output(out, inputs)
    png = v.get("png")
    if png is not None:
        check_output(png, [*inputs, out], option="--png")
    if stage.check is not None:
        stage.check(p, v, inputs)
    path = stage.call(p, v)
    if path is None:  # a process that writes nothing (a DDP rank but 0)
        return
    if png is not None:
        draw_picture(stage, path, png)
    for written in (path, png) if png is not None else (path,):
        _done(written)


def _add_command(stage: Stage) -> None:
    def command(**values) -> None:
        run_stage(stage, values)

    parameters = _parameters(stage)
    command.__signature__ = inspect.Signature(parameters)
    command.__annotations__ = {p.name: p.annotation for p in parameters}
    command.__name__ = stage.name.replace("-", "_")
    app.command(stage.name, help=stage.help)(command)


STAGES = collect(STAGE_MODULES)
"""Every registered stage, in pipeline order."""
for _stage in STAGES:
    _add_command(_stage)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"e2eplan {__version__}")
        raise typer.Exit()


@app.callback()
def _root(version: Annotated[bool, typer.Option("--version", callback=_version, is_eager=True, help="Print the version and exit.")] = False) -> None:
    """The root options (--version); the help shown is the app's."""


# ----------------------------------------------------------------------------- tools


@app.command("inspect")
def inspect_(
    file: Annotated[Path, typer.Argument(help="Any e2eplan artifact (.h5).")],
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object (schema, provenance, datasets, summary, valid, problems).")] = False,
    png: Annotated[Optional[Path], typer.Option("--png", help="Write a picture: worlds (top view), experts (trajectories over the world), primitives (the library), dataset (depth images and the camera's view), rollout (the flown path), model (training history).")] = None,
    world: Annotated[Optional[str], typer.Option("--world", help="With --png on a worlds or experts file: which world, by index (0, 1, ...) or name (default: the first, or the one with most trajectories).")] = None,
    sample: Annotated[Optional[int], typer.Option("--sample", min=0, help="With a dataset file: draw sample N with its labels (the expert's constraint points and cubes projected into the depth image, beside top and side views); implies --png (default name: <file>.sample<N>.png).")] = None,
    debug: DebugOpt = False,
) -> None:
    """Show an artifact's schema, provenance and summary, and validate it (exit 1 when invalid)."""
    from e2eplan.artifacts import describe_file
    from e2eplan.outputs import check_output
    from e2eplan.show import json_default, print_info

    import_modules(SCHEMA_MODULES)
    if sample is not None and png is None:
        png = file.with_name(f"{file.stem}.sample{sample}.png")
    if png is not None:
        check_output(png, [file], option="--png")
    info = describe_file(file)
    draw = inspect_picture(STAGES, file, info, {"world": world, "sample": sample}) if png is not None else None  # refuse bad options before printing
    typer.echo(json.dumps(info, indent=2, sort_keys=False, default=json_default)) if as_json else print_info(info)
    if draw is not None:
        draw(png)
        _done(png)
    if not info["valid"]:
        raise E2eplanError(f"{file}: invalid: {info['problems'][0]}" + (f" (+{len(info['problems']) - 1} more)" if len(info["problems"]) > 1 else ""))


@app.command("params")
def params_(preset: PresetOpt = None, params: ParamsOpt = None, set_: SetOpt = None,
            as_yaml: Annotated[bool, typer.Option("--yaml", help="Print the resolved configuration as a params YAML file.")] = False,
            debug: DebugOpt = False) -> None:
    """List every configuration key with its resolved value and what it means."""
    from e2eplan.config import describe, to_dict

    p = _params(preset, params, set_)
    if as_yaml:
        import yaml

        typer.echo(yaml.safe_dump(to_dict(p), sort_keys=False))
        return
    from e2eplan.show import print_params

    print_params(describe(p))


@app.command("export")
def export_(
    model: Annotated[Path, typer.Option("--model", help="Model artifact (schema e2eplan/model), read with every check of the model reader.")] = Path("model.h5"),
    out: Annotated[Path, typer.Option("--out", help="Output ONNX graph (opset 17): depth, velocity, acceleration, goal, k in; primitive, centers, half, logits out.")] = Path("model.onnx"),
    debug: DebugOpt = False,
) -> None:
    """Write the planner network as one ONNX graph (input normalisation, top-k and corridors inside) for ONNX Runtime."""
    from e2eplan.model.onnx import onnx_available, write_onnx
    from e2eplan.outputs import check_input, check_output

    check_output(out, [check_input(model, "--model")])
    if not onnx_available():
        raise E2eplanError("export needs the onnx and onnxruntime packages: pip install 'e2eplan[onnx]'")
    from e2eplan.model.io import load_trained

    net, _, _ = load_trained(model)
    worst = write_onnx(net, out)
    typer.echo(f"checked against the torch network in ONNX Runtime: outputs within {worst:.1e} (relative beyond 1)", err=True)
    _done(out)


# ----------------------------------------------------------------------------- entry point


def main(argv: list[str] | None = None) -> int:
    """Console entry point: run the app, turn every error into one line and an exit status.

    ``--debug`` is read here, before parsing, because an error may come from the parsing itself."""
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv or os.environ.get("E2EPLAN_DEBUG") == "1"
    command = typer.main.get_command(app)
    if not argv:  # no command: the help, and success (not a usage error)
        with typer.Context(command, info_name="e2eplan", help_option_names=["-h", "--help"]) as ctx:
            typer.echo(command.get_help(ctx))
        return 0
    try:
        with stop_on_signals():
            return _dispatch(command, argv, debug)
    except Stopped as exc:
        typer.echo(stop_message(exc.signum), err=True)
        return 128 + int(exc.signum)


def _fail(message: str, code: int, debug: bool) -> int:
    """The one line on stderr (after the traceback with ``--debug``) and the exit status."""
    if debug:
        traceback.print_exc()
    typer.echo(message, err=True)
    return code


def _dispatch(command, argv: list[str], debug: bool) -> int:
    try:
        result = command.main(args=argv, prog_name="e2eplan", standalone_mode=False)
        return int(result or 0)
    except _Exit as exc:
        return int(exc.exit_code)
    except _Abort as exc:
        if isinstance(exc.__cause__, KeyboardInterrupt):
            return _fail(stop_message(signal.SIGINT), 130, False)
        return _fail("e2eplan: aborted", 1, False)
    except _cx.UsageError as exc:
        hint = f" (see 'e2eplan {exc.ctx.info_name} --help')" if exc.ctx is not None and exc.ctx.info_name != "e2eplan" else " (see 'e2eplan --help')"
        return _fail(f"e2eplan: usage error: {one_line(exc.format_message())}{hint}", 2, False)
    except _cx.ClickException as exc:
        return _fail(f"e2eplan: error: {one_line(exc.format_message())}", 1, False)
    except ConfigError as exc:
        return _fail(f"e2eplan: usage error: {one_line(exc)}", 2, debug)
    except E2eplanError as exc:
        return _fail(f"e2eplan: error: {one_line(exc)}", 1, debug)
    except KeyboardInterrupt:
        return _fail(stop_message(signal.SIGINT), 130, False)
    except Exception as exc:  # a bug or an unforeseen input: still one line, the traceback with --debug
        hint = "" if debug else " (run with --debug for the traceback)"
        return _fail(f"e2eplan: error: {type(exc).__name__}: {one_line(exc)}{hint}", 1, debug)


def run() -> None:  # pragma: no cover - thin wrapper
    sys.exit(main())


if __name__ == "__main__":  # pragma: no cover
    run()
