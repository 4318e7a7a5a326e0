"""The stage registry (e2eplan.registry) against the CLI built from it and against dvc.yaml; the one
``--png`` rule; ``--debug``."""

from __future__ import annotations

import dataclasses
import inspect
import shlex
from pathlib import Path

import pytest
import yaml

from e2eplan import cli
from e2eplan.registry import Picture, Stage, draw_picture, import_modules, pictures

ROOT = Path(__file__).resolve().parent.parent
STAGES = {s.name: s for s in cli.STAGES}
SHARED_VALUED = {"--preset", "--params", "--set", "--workers", "--scheduler", "--png"}
SHARED_FLAGS = {"--quiet", "-q", "--debug"}


def _command(name: str):
    import typer

    return typer.main.get_command(cli.app).commands[name]


def _options(stage: Stage) -> set[str]:
    return {i.option for i in stage.inputs} | {"--out"} | {o.flag for o in stage.options}


def test_every_stage_module_declares_one_stage_with_known_sections_and_schemas():
    from e2eplan.config import Params
    from e2eplan.schemas import registered_schemas

    import_modules(cli.SCHEMA_MODULES)
    schemas = set(registered_schemas())
    sections = {f.name for f in dataclasses.fields(Params)}
    assert list(STAGES) == ["gen-worlds", "record-experts", "build-primitives", "render-dataset", "aggregate", "fly", "train", "bench"]
    for s in cli.STAGES:
        assert set(s.sections) <= sections, (s.name, s.sections)
        assert {i.schema for i in s.inputs} <= schemas, s.name
        assert s.output.schema is None or s.output.schema in schemas, s.name
        if s.run is None:  # main takes params, the inputs in order, then out
            names = list(inspect.signature(s.main).parameters)
            assert names[1:len(s.inputs) + 2] == [i.name for i in s.inputs] + ["out"], s.name


@pytest.mark.parametrize("name", list(STAGES))
def test_each_command_has_the_declared_and_the_shared_options(name):
    s = STAGES[name]
    have = {o for p in _command(name).params for o in p.opts}
    want = _options(s) | {"--preset", "--params", "--set", "--quiet", "-q", "--debug"}
    want |= {"--workers", "--scheduler"} if s.sharded else set()
    want |= {"--png"} if s.picture is not None and s.picture.help is not None else set()
    assert have - {"--help", "-h"} == want, sorted(have ^ want)


def test_inspect_draws_every_registered_picture():
    assert set(pictures(cli.STAGES)) == {"e2eplan/worlds", "e2eplan/experts", "e2eplan/primitives", "e2eplan/dataset",
                                          "e2eplan/rollout", "e2eplan/model"}
    drawn = pictures(cli.STAGES)
    assert drawn["e2eplan/worlds"].options == drawn["e2eplan/experts"].options == ("world",)
    assert drawn["e2eplan/dataset"].options == ("sample",)


def _parse(cmd: str) -> tuple[str, dict[str, list[str]]]:
    """``e2eplan NAME --opt value ... --flag`` → (NAME, option → values)."""
    argv = shlex.split(cmd)
    assert argv[0] == "e2eplan", cmd
    values: dict[str, list[str]] = {}
    i = 2
    while i < len(argv):
        opt = argv[i]
        assert opt.startswith("-"), (cmd, opt)
        if opt in SHARED_FLAGS:
            values.setdefault(opt, [])
            i += 1
            continue
        values.setdefault(opt, []).append(argv[i + 1])
        i += 2
    return argv[1], values


def _paths(entries) -> list[str]:
    return [e if isinstance(e, str) else next(iter(e)) for e in entries or []]


DVC = yaml.safe_load((ROOT / "dvc.yaml").read_text())["stages"]


@pytest.mark.parametrize("dvc_name", list(DVC))
def test_dvc_yaml_matches_the_registry(dvc_name):
    """Each DVC stage runs a registered command with its declared options only; its artifact deps are
    exactly the inputs the command is given (every input with a default given explicitly), its outs
    the command's --out (files under it for a folder), its params the stage's sections, its plots the --png."""
    st = DVC[dvc_name]
    name, values = _parse(st["cmd"])
    assert name in STAGES, f"{dvc_name}: {name} is not a registered stage"
    s = STAGES[name]
    unknown = set(values) - _options(s) - SHARED_VALUED - SHARED_FLAGS
    assert not unknown, f"{dvc_name}: options {sorted(unknown)} are not declared by {name}"
    for i in s.inputs:
        if i.default is not None:
            assert i.option in values, f"{dvc_name}: {i.option} not given; DVC would not see the input {i.default}"
    given = sorted(v for i in s.inputs for v in values.get(i.option, []))
    artifacts = sorted(d for d in st["deps"] if not d.startswith("e2eplan"))
    assert artifacts == given, f"{dvc_name}: artifact deps {artifacts}, the command reads {given}"
    out = values["--out"]
    assert len(out) == 1
    outs = _paths(st["outs"])
    if s.output.folder:
        assert outs and all(o.startswith(out[0].rstrip("/") + "/") for o in outs), (dvc_name, outs)
    else:
        assert outs == out, (dvc_name, outs, out)
    sections = {(p if isinstance(p, str) else next(iter(p))).split(".")[0] for p in st.get("params", [])}
    assert sections == set(s.sections), f"{dvc_name}: params sections {sorted(sections)}, {name} reads {sorted(s.sections)}"
    assert set(values.get("--png", [])) <= set(_paths(st.get("plots"))), f"{dvc_name}: the --png is not among the plots"


def test_dvc_yaml_runs_every_pipeline_stage():
    ran = {_parse(st["cmd"])[0] for st in DVC.values()}
    assert set(STAGES) - ran == {"fly"}  # fly is one episode by hand, not a pipeline stage


# --------------------------------------------------------------------------- the --png rule and --debug


def _boom(*a, **k):
    raise RuntimeError("no canvas")


def test_a_failing_picture_keeps_the_artifact(tmp_path, monkeypatch, capsys):
    """gen-worlds --png with a picture that raises: exit 1, one line naming both files, the
    artifact present and valid, no PNG."""
    from e2eplan.artifacts import describe_file
    from e2eplan.world import plot

    monkeypatch.setattr(plot, "save_world_png", _boom)
    monkeypatch.chdir(tmp_path)
    code = cli.main(["gen-worlds", "--preset", "tiny", "--out", "w.h5", "--png", "w.png", "-q"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1 and err == ["e2eplan: error: wrote w.h5, but not the picture w.png: no canvas"], err
    assert describe_file(tmp_path / "w.h5")["valid"] and not (tmp_path / "w.png").exists()


@pytest.mark.parametrize("name", [n for n, s in STAGES.items() if s.picture is not None and s.picture.help is not None])
def test_every_stage_picture_failure_is_one_line_naming_the_artifact(name, tmp_path):
    from e2eplan.errors import E2eplanError

    s = dataclasses.replace(STAGES[name], picture=Picture(_boom, help="x"))
    artifact = tmp_path / "a.h5"
    with pytest.raises(E2eplanError, match=rf"^wrote {artifact}, but not the picture {tmp_path / 'a.png'}: "):
        draw_picture(s, artifact, tmp_path / "a.png")


def test_debug_prints_the_traceback_above_the_line_and_keeps_the_status(tmp_path, capsys):
    assert cli.main(["inspect", str(tmp_path / "nope.h5")]) == 1
    plain = capsys.readouterr().err.strip().splitlines()
    assert cli.main(["inspect", str(tmp_path / "nope.h5"), "--debug"]) == 1
    debug = capsys.readouterr().err.strip().splitlines()
    assert len(plain) == 1 and debug[0].startswith("Traceback") and debug[-1] == plain[0]
    assert cli.main(["gen-worlds", "--set", "gen_worlds.count=-1", "--debug", "--out", str(tmp_path / "w.h5")]) == 2
    assert "Traceback" in capsys.readouterr().err and not (tmp_path / "w.h5").exists()
