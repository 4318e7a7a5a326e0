"""The command line: success paths and a bad-input table (one line on stderr, exit != 0, no traceback)."""

import json
import os
import subprocess
import sys

import h5py
import pytest

from tests.support.pictures import dark, ink, read_png

CLI = [sys.executable, "-m", "e2eplan.cli"]


def run(*args, cwd=None):
    env = {**os.environ, "DVC_NO_ANALYTICS": "1"}
    return subprocess.run([*CLI, *args], capture_output=True, text=True, cwd=cwd, env=env, timeout=120)


def run_here(args, cwd, capfd, monkeypatch):
    """``e2eplan ARGS`` in this process (``cli.main``, what the command runs after its imports):
    → (exit status, stdout, stderr). The bad-input tables run here, without a Python start each;
    test_bad_input_from_a_new_interpreter runs one case as the installed command does."""
    from e2eplan.cli import main

    monkeypatch.chdir(cwd)
    capfd.readouterr()
    code = main(list(args))
    out, err = capfd.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def worlds(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli")
    out = d / "w.h5"
    proc = run("gen-worlds", "--preset", "tiny", "--out", str(out), "-q", cwd=d)
    assert proc.returncode == 0, proc.stderr
    return out


def test_gen_worlds_then_inspect_json(worlds, tmp_path):
    proc = run("inspect", str(worlds), "--json", "--png", str(tmp_path / "w.png"))
    assert proc.returncode == 0, proc.stderr
    info = json.loads(proc.stdout)
    assert info["schema"] == "e2eplan/worlds" and info["schema_version"] == 1
    assert info["valid"] is True and info["problems"] == []
    assert info["summary"]["worlds"] == 3
    assert info["config"]["gen_worlds"]["count"] == 3
    img = read_png(tmp_path / "w.png")  # the first world from above: its obstacles dark grey on white
    assert img.shape[:2] == (660, 660) and dark(img, (0.15, 0.95, 0.1, 0.88)) > 0.008 and ink(img, (0.97, 1, 0, 1)) == 0


def test_params_lists_documented_keys():
    proc = run("params", "--preset", "tiny")
    assert proc.returncode == 0, proc.stderr
    assert "gen_worlds.count" in proc.stdout and "Number of worlds" in proc.stdout


def _truncated(tmp_path, worlds):
    p = tmp_path / "cut.h5"
    p.write_bytes(worlds.read_bytes()[:2000])
    return p


def _wrong_schema(tmp_path, worlds):
    p = tmp_path / "foreign.h5"
    with h5py.File(p, "w") as f:
        f.attrs["schema"] = "someone/else"
        f.attrs["schema_version"] = 1
    return p


BAD = [
    ("missing file", lambda t, w: ["inspect", str(t / "nope.h5")], 1, "no such file"),
    ("truncated file", lambda t, w: ["inspect", str(_truncated(t, w))], 1, "truncated or corrupt"),
    ("wrong schema", lambda t, w: ["inspect", str(_wrong_schema(t, w))], 1, "unknown schema someone/else"),
    ("negative size", lambda t, w: ["gen-worlds", "--out", str(t / "x.h5"), "--set", "gen_worlds.width=-5"], 2, "gen_worlds.width"),
    ("unknown --set key", lambda t, w: ["gen-worlds", "--out", str(t / "x.h5"), "--set", "gen_worlds.cuont=2"], 2, "gen_worlds.cuont"),
    ("bad preset", lambda t, w: ["gen-worlds", "--out", str(t / "x.h5"), "--preset", "huge"], 2, "unknown preset 'huge'"),
    ("unknown option", lambda t, w: ["gen-worlds", "--bogus"], 2, "--bogus"),
    ("bad --set syntax", lambda t, w: ["gen-worlds", "--set", "count"], 2, "section.key=value"),
    ("zero workers", lambda t, w: ["gen-worlds", "--workers", "0"], 2, "--workers"),
    ("missing params file", lambda t, w: ["gen-worlds", "--params", str(t / "p.yaml")], 2, "no such params file"),
]


@pytest.mark.parametrize("name, args, code, needle", BAD, ids=[b[0] for b in BAD])
def test_bad_input(name, args, code, needle, tmp_path, worlds, capfd, monkeypatch):
    got, out, err = run_here(args(tmp_path, worlds), tmp_path, capfd, monkeypatch)
    assert got == code, (got, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert needle in lines[0]
    assert "Traceback" not in err + out
    assert not (tmp_path / "x.h5").exists()


def test_bad_input_from_a_new_interpreter(tmp_path, worlds):
    """One case of the table through ``python -m e2eplan.cli``: the same line and status from
    the interpreter's own exit."""
    proc = run("gen-worlds", "--out", str(tmp_path / "x.h5"), "--set", "gen_worlds.width=-5", cwd=tmp_path)
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert "gen_worlds.width" in proc.stderr and "Traceback" not in proc.stderr + proc.stdout
    assert not (tmp_path / "x.h5").exists()


def test_debug_shows_traceback(tmp_path):
    proc = run("inspect", str(tmp_path / "nope.h5"), "--debug")
    assert proc.returncode != 0
    assert "Traceback" in proc.stderr


STAGE_BAD = [
    ("worlds of the wrong schema", ["record-experts", "--worlds", "primitives.h5", "--out", "x.h5"], 1, "wrong schema: expected e2eplan/worlds"),
    ("missing worlds", ["record-experts", "--worlds", "nope.h5", "--out", "x.h5"], 1, "no such file"),
    ("K larger than the data", ["build-primitives", "--experts", "experts.h5", "--out", "x.h5", "--set", "build_primitives.k=100000"], 2, "build_primitives.k"),
    ("other N lambda", ["build-primitives", "--experts", "experts.h5", "--out", "x.h5", "--set", "common.lam=4"], 1, "incompatible Nλ"),
    ("primitives of other experts", ["render-dataset", "--worlds", "worlds.h5", "--experts", "other.h5", "--primitives", "primitives.h5", "--out", "x.h5"], 1, "another experts file"),
    ("truncated experts", ["build-primitives", "--experts", "cut.h5", "--out", "x.h5"], 1, "truncated or corrupt"),
]


@pytest.mark.parametrize("name, args, code, needle", STAGE_BAD, ids=[b[0] for b in STAGE_BAD])
def test_stage_bad_input(name, args, code, needle, tiny_stage_inputs, capfd, monkeypatch):
    d = tiny_stage_inputs
    (d / "cut.h5").write_bytes((d / "experts.h5").read_bytes()[:4000])
    got, _, err = run_here([*args, "--preset", "tiny", "-q"], d, capfd, monkeypatch)
    assert got == code, (got, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert needle in lines[0]
    assert "Traceback" not in err
    assert not (d / "x.h5").exists()
