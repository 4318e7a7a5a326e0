"""The stage registry: what each stage is, declared beside its code (nerfstudio's method registry).

Each ``<stage>/stage.py`` declares ``STAGE = Stage(...)``: its name (the CLI command), its inputs by
option and schema, its output and schema, the params sections it reads, its ``main`` and its
picture. This module knows no stage; ``e2eplan.cli`` imports the stage modules, collects their
declarations (:func:`collect`) and builds one command per stage with the shared options, and
``tests/test_registry.py`` holds ``dvc.yaml`` to the same declarations.

A stage command runs in one order: resolve the params; refuse a missing input, a bad ``--out`` and
a bad ``--png`` (before any work); the stage's own checks (:attr:`Stage.check`); the work
(:meth:`Stage.call`); then the picture. The ``--png`` rule is the same for every stage: the
artifact is written first and stays when the picture fails (:func:`draw_picture`: one line,
``wrote OUT, but not the picture PNG: why``, exit 1).
"""

from __future__ import annotations

import importlib
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from e2eplan.errors import E2eplanError

Draw = Callable[[Path], None]
"""Draws the picture into a PNG path."""


@dataclass(frozen=True)
class Input:
    """An input artifact, given by one option."""

    option: str
    """The command's option, e.g. ``--worlds``."""
    schema: str
    """The schema the artifact must have, e.g. ``e2eplan/worlds``."""
    help: str
    """The option's help line."""
    default: str | None = None
    """The file name without the option; None: the input is optional (no default)."""
    repeat: bool = False
    """Repeatable (``train --dataset A --dataset B``); without the option: ``[default]``."""

    @property
    def name(self) -> str:
        """The Python name of the option's value (``--worlds`` → ``worlds``)."""
        return self.option.lstrip("-").replace("-", "_")


@dataclass(frozen=True)
class Output:
    """The stage's output (``--out``): one artifact, or a folder of them."""

    schema: str | None
    """The artifact's schema; None for a folder."""
    default: str
    """The file (or folder) name without ``--out``."""
    help: str
    """The option's help line."""

    @property
    def folder(self) -> bool:
        """Whether the stage writes a folder (checked as one before any work)."""
        return self.schema is None


@dataclass(frozen=True)
class Option:
    """A stage's own option (not an artifact), e.g. ``train --mode``."""

    flag: str
    """The option, e.g. ``--mode``."""
    type: Any
    """Its Python type (``str``, ``int``, ``Optional[Path]``, ...)."""
    default: Any
    """Its default; ``...`` for a required option."""
    help: str
    """The option's help line."""
    name: str | None = None
    """The Python name of its value (default: from the flag, ``--latency-ms`` → ``latency_ms``)."""
    limits: Mapping[str, Any] = field(default_factory=dict)
    """Bounds the parser enforces (``min``, ``max``): a value outside is a usage error (exit 2)."""

    @property
    def key(self) -> str:
        return self.name or self.flag.lstrip("-").replace("-", "_")


@dataclass(frozen=True)
class Picture:
    """How to draw an artifact of one schema (the stage's ``--png`` and ``e2eplan inspect --png``)."""

    prepare: Callable[..., Draw]
    """``prepare(file, info, world=None, sample=None)`` → ``draw(png)``: checks what the picture
    needs (its options, the inputs it reads) and raises before anything is written. ``info``: the
    file's description (``schema``, ``inputs``, ``config``, ``summary``: :func:`~e2eplan.artifacts.describe_file`)."""
    help: str | None = None
    """The help of the stage command's ``--png``; None: the command has no ``--png`` (only ``inspect`` draws it)."""
    options: tuple[str, ...] = ()
    """The ``inspect`` options it takes: ``world`` (``--world``), ``sample`` (``--sample``)."""


@dataclass(frozen=True)
class Stage:
    """What a stage is: the command, its artifacts, its config sections, its work and its picture."""

    name: str
    """The CLI command (and, with ``_`` for ``-``, the DVC stage), e.g. ``gen-worlds``."""
    help: str
    """The command's help text (first line: the summary in ``e2eplan --help``)."""
    inputs: tuple[Input, ...]
    """Its input artifacts, in the order ``main`` takes them."""
    output: Output
    """Its output (``--out``)."""
    sections: tuple[str, ...]
    """The params sections it reads (``common`` included where it reads common keys)."""
    main: Callable[..., Path]
    """``main(params, *inputs, out, **options)`` → the artifact written."""
    picture: Picture | None = None
    """How to draw its output (None: no picture)."""
    options: tuple[Option, ...] = ()
    """Its own options, after the inputs and ``--out``."""
    sharded: bool = False
    """Whether it takes ``--workers`` and ``--scheduler`` (its result does not depend on them)."""
    run: Callable[[Any, dict], Path | None] | None = None
    """``run(params, values)`` when ``main`` needs more than its inputs, ``out``, the shards and
    ``quiet`` (values: every option by :attr:`Input.name` / :attr:`Option.key`); returns the
    artifact, or None when this process writes nothing (a DDP rank but 0)."""
    check: Callable[[Any, dict, list[Path]], None] | None = None
    """Its own checks of the option values before any work (after the inputs and outputs)."""

    def call(self, params: Any, values: dict) -> Path | None:
        """Do the work: :attr:`run`, or ``main(params, *inputs, out, [workers, scheduler,] quiet)``."""
        if self.run is not None:
            return self.run(params, values)
        shards = {"workers": values["workers"], "scheduler": values["scheduler"]} if self.sharded else {}
        return self.main(params, *(values[i.name] for i in self.inputs), values["out"], **shards, quiet=values["quiet"])


def collect(modules: tuple[str, ...]) -> list[Stage]:
    """The ``STAGE`` of each module, in order (names unique)."""
    stages = [importlib.import_module(m).STAGE for m in modules]
    names = [s.name for s in stages]
    if len(set(names)) != len(names):
        raise ValueError(f"stage names repeat: {names}")
    return stages


def import_modules(modules: tuple[str, ...]) -> None:
    """Import each module that is there (e.g. every module that registers a schema, for ``inspect``);
    a missing optional part is passed over (its files then show as of an unknown schema)."""
    for module in modules:
        try:
            importlib.import_module(module)
        except ImportError:  # pragma: no cover - an optional dependency missing
            pass


def pictures(stages: list[Stage]) -> dict[str, Picture]:
    """Schema → the picture that draws it (the first stage writing that schema with one)."""
    out: dict[str, Picture] = {}
    for s in stages:
        if s.picture is not None and s.output.schema is not None:
            out.setdefault(s.output.schema, s.picture)
    return out


def inspect_picture(stages: list[Stage], file: Path, info: dict, given: dict) -> Draw:
    """``inspect --png``: the registered picture of the artifact's schema, the options ``given``
    (``world``, ``sample``: None when not given) checked against it; ``draw(png)`` (raises before any output)."""
    from e2eplan.errors import ConfigError

    schema, drawn = info["schema"], pictures(stages)
    picture = drawn.get(schema)
    for option, value in given.items():
        if value is not None and (picture is None or option not in picture.options):
            takes = [s.split("/")[-1] for s, pic in drawn.items() if option in pic.options]
            if option == "sample":
                raise ConfigError(f"--sample: {file} is {schema}, not a {' or '.join(takes)}")
            raise ConfigError(f"--{option}: {file} is {schema}; --{option} applies to {' and '.join(takes)} files")
    if not info["valid"]:
        raise E2eplanError(f"{file}: invalid, no picture: {info['problems'][0]}")
    if picture is None:
        raise E2eplanError(f"{file}: no picture for schema {schema}")
    return picture.prepare(file, info, **{option: given[option] for option in picture.options})


def recorded_input(file: str | os.PathLike, info: Mapping, key: str) -> Path:
    """The input ``key`` an artifact was built from (its recorded path), which its picture needs."""
    path = ((info.get("inputs") or {}).get(key) or {}).get("path")
    if not path or not Path(path).exists():
        raise E2eplanError(f"{file}: its {key} input {path!r} is not there; the picture needs it")
    return Path(path)


def written_info(path: str | os.PathLike, schema: str) -> dict:
    """What a picture reads of an artifact just written (schema, inputs, config), without the whole
    validation ``inspect`` runs (the writer hashed it a moment ago)."""
    from e2eplan.artifacts import artifact_config, open_artifact, recorded_inputs

    with open_artifact(path, schema) as f:
        config = artifact_config(f)
    return {"schema": schema, "inputs": recorded_inputs(path, schema), "config": config, "valid": True,
            "problems": [], "summary": {}}


def one_line(text: object) -> str:
    """``text`` (an exception, a message) on one line: white space folded."""
    return " ".join(str(text).split())


def draw_picture(stage: Stage, artifact: Path, png: Path) -> None:
    """Draw ``png`` from the ``artifact`` the stage just wrote; the artifact stays if that fails
    (E2eplanError ``wrote ARTIFACT, but not the picture PNG: why``: one line, exit 1)."""
    try:
        stage.picture.prepare(artifact, written_info(artifact, stage.output.schema))(png)
    except Exception as exc:
        raise E2eplanError(f"wrote {artifact}, but not the picture {png}: {one_line(exc)}") from exc
