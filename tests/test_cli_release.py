"""CLI entry points and options of the release: no arguments, --version, inspect --world/--sample."""

from __future__ import annotations

import pytest

from e2eplan import __version__
from e2eplan.cli import main


@pytest.fixture
def run(monkeypatch, capsys, tmp_path):
    def call(*args):
        monkeypatch.chdir(tmp_path)
        capsys.readouterr()
        code = main(list(args))
        out = capsys.readouterr()
        return code, out.out, out.err
    return call


def test_no_arguments_prints_help_and_succeeds(run):
    code, out, err = run()
    assert code == 0 and "Usage: e2eplan" in out and "gen-worlds" in out and err == ""


def test_version(run):
    assert run("--version") == (0, f"e2eplan {__version__}\n", "")


def test_inspect_world_by_index_or_name_checked_before_printing(run, tmp_path):
    assert run("gen-worlds", "--preset", "tiny", "--out", "w.h5", "-q")[0] == 0
    code, out, err = run("inspect", "w.h5", "--png", "a.png", "--world", "3")
    assert code == 2 and out == "" and "--world 3: w.h5 has worlds 0..2" in err
    code, out, err = run("inspect", "w.h5", "--png", "a.png", "--world", "world_9")
    assert code == 2 and out == "" and "no such world" in err and "world_0000" in err
    code, out, err = run("inspect", "w.h5", "--sample", "1")
    assert code == 2 and out == "" and "not a dataset" in err
    assert not (tmp_path / "a.png").exists()
    by_index = run("inspect", "w.h5", "--png", "i.png", "--world", "1")
    by_name = run("inspect", "w.h5", "--png", "n.png", "--world", "world_0001")
    first = run("inspect", "w.h5", "--png", "f.png")
    assert by_index[0] == by_name[0] == first[0] == 0
    assert (tmp_path / "i.png").read_bytes() == (tmp_path / "n.png").read_bytes() != (tmp_path / "f.png").read_bytes()
