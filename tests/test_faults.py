"""Bad inputs and faults: changed or malformed artifacts refused by name, outputs checked before
the work, SIGINT/SIGTERM/SIGKILL of a stage with workers (no orphan, no stale temporary)."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from e2eplan.artifacts import _hashes, remove_stale_temporaries
from e2eplan.errors import ArtifactError
from e2eplan.expert.io import read_experts
from e2eplan.primitives.io import read_primitives
from e2eplan.render.dataset_io import read_dataset
from e2eplan.world.io import read_worlds
from tests.support.tiny_art import SMALL

ROOT = Path(__file__).resolve().parent.parent
ENV = {**os.environ, "DVC_NO_ANALYTICS": "1", "MPLBACKEND": "Agg", "PYTHONPATH": str(ROOT)}
CLI = [sys.executable, "-m", "e2eplan.cli"]


def cli(*args, cwd, timeout=300):
    return subprocess.run([*CLI, *args], cwd=cwd, env=ENV, capture_output=True, text=True, timeout=timeout)


@pytest.fixture
def main_in(monkeypatch, capsys):
    """Run ``e2eplan.cli.main`` in this process (no start-up cost): (args, cwd) -> result with
    returncode, stdout, stderr, like a subprocess."""
    from types import SimpleNamespace

    from e2eplan.cli import main

    def run(*args, cwd):
        monkeypatch.chdir(cwd)
        capsys.readouterr()
        code = main([*args])
        out = capsys.readouterr()
        return SimpleNamespace(returncode=code, stdout=out.out, stderr=out.err)

    return run


@pytest.fixture(scope="module")
def art(tiny_art):
    """The suite's tiny worlds, experts, primitives and dataset files (tests/conftest.py
    ``tiny_art``): shared, copy before changing."""
    return tiny_art


def _copy(art, name, tmp_path):
    dst = tmp_path / name
    shutil.copy(art / name, dst)
    return dst


def _rehash(f):
    """What a buggy writer would do: store hashes that match the (bad) content."""
    content, objects = _hashes(f)
    f.attrs["content_sha256"] = content
    f.attrs["object_sha256"] = json.dumps(objects, sort_keys=True)


def _set(name, dataset, index, value, rehash=False):
    def tamper(path):
        with h5py.File(path, "r+") as f:
            f[dataset][index] = value
            if rehash:
                _rehash(f)
    return name, tamper


def _del_attr(name, attr):
    def tamper(path):
        with h5py.File(path, "r+") as f:
            del f.attrs[attr]
    return name, tamper


def _set_attr(name, attr, value):
    def tamper(path):
        with h5py.File(path, "r+") as f:
            f.attrs[attr] = value
    return name, tamper


def _retype(name, dataset, dtype):
    def tamper(path):
        with h5py.File(path, "r+") as f:
            data = f[dataset][()].astype(dtype)
            del f[dataset]
            f.create_dataset(dataset, data=data)
    return name, tamper


def _flip_bytes(name, dataset):
    """Overwrite bytes inside a dataset's storage on disk (bit rot, a bad copy)."""
    def tamper(path):
        with h5py.File(path, "r") as f:
            ds = f[dataset]
            offset = ds.id.get_offset() if ds.chunks is None else ds.id.get_chunk_info(0).byte_offset
            size = ds.id.get_storage_size() if ds.chunks is None else ds.id.get_chunk_info(0).size
        with open(path, "r+b") as fh:
            fh.seek(offset + size // 3)
            fh.write(b"\xa5" * max(8, size // 3))
    return name, tamper


READERS = {"worlds.h5": read_worlds, "experts.h5": read_experts, "primitives.h5": read_primitives,
           "dataset.h5": read_dataset}

TAMPER = [
    ("NaN points", *_set("experts.h5", "trajectories/points", (0, 0, 0), np.nan), "trajectories/points"),
    ("inf duration", *_set("experts.h5", "trajectories/durations", (0, 0), np.inf), "trajectories/durations"),
    ("deleted lam", *_del_attr("experts.h5", "lam"), "'lam'"),
    ("float world", *_retype("experts.h5", "trajectories/world", np.float64), "trajectories/world"),
    ("changed value", *_set("experts.h5", "trajectories/goal", (1, 0), 3.0), "dataset trajectories/goal changed"),
    ("corrupted bytes", *_flip_bytes("worlds.h5", "worlds/world_0000/columns"), "worlds/world_0000/columns"),
    ("NaN distance, rehashed", *_set("primitives.h5", "distance", 0, np.nan, rehash=True), "distance has non-finite"),
    ("label out of range", *_set("primitives.h5", "assignment", 0, 99, rehash=True), "assignment has labels outside"),
    ("NaN label point", *_set("dataset.h5", "label_points", (0, 0, 0), np.nan), "label_points"),
    ("corrupted gzip chunk", *_flip_bytes("dataset.h5", "depth"), "dataset depth is unreadable"),
    ("string schema_version", *_set_attr("worlds.h5", "schema_version", "1"), "version: expected 1, found '1'"),
]


@pytest.mark.parametrize("case, name, tamper, needle", TAMPER, ids=[t[0] for t in TAMPER])
def test_readers_refuse_changed_or_malformed_files(case, name, tamper, needle, art, tmp_path):
    path = _copy(art, name, tmp_path)
    tamper(path)
    with pytest.raises(ArtifactError) as err:
        READERS[name](path)
    message = str(err.value)
    assert str(path) in message and needle in message, message
    assert "\n" not in message


def test_stage_and_inspect_refuse_changed_inputs_in_one_line(art, tmp_path, main_in):
    for name in ("worlds.h5", "experts.h5", "primitives.h5"):
        _copy(art, name, tmp_path)
    _set("experts.h5", "trajectories/points", (0, 0, 0), np.nan)[1](tmp_path / "experts.h5")
    proc = main_in("build-primitives", "--preset", "tiny", "--experts", "experts.h5", "--out", "p2.h5", "-q", cwd=tmp_path)
    assert proc.returncode == 1 and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert "experts.h5" in proc.stderr and "trajectories/points" in proc.stderr
    assert not (tmp_path / "p2.h5").exists()
    # a corrupted chunk and a string schema_version: one line naming the file, with --json too
    bad = _copy(art, "dataset.h5", tmp_path)
    _flip_bytes("dataset.h5", "depth")[1](bad)
    with h5py.File(tmp_path / "worlds.h5", "r+") as f:
        f.attrs["schema_version"] = "1"
    for target, needle in ((bad, "dataset depth is unreadable"), (tmp_path / "worlds.h5", "schema_version '1' is not an integer")):
        for extra in ([], ["--json"]):
            proc = main_in("inspect", str(target), *extra, cwd=tmp_path)
            assert proc.returncode == 1, proc.stderr
            lines = proc.stderr.strip().splitlines()
            assert len(lines) == 1 and str(target) in lines[0] and needle in lines[0], proc.stderr
            assert "Traceback" not in proc.stderr + proc.stdout
            if extra:
                info = json.loads(proc.stdout)
                assert info["valid"] is False and any(needle in p for p in info["problems"])


def test_inspect_names_the_dataset_whose_bytes_changed(art, tmp_path, main_in):
    path = _copy(art, "dataset.h5", tmp_path)
    with h5py.File(path, "r+") as f:
        f["velocity"][3, 1] += 0.5
    proc = main_in("inspect", str(path), "--json", cwd=tmp_path)
    assert proc.returncode == 1
    problems = json.loads(proc.stdout)["problems"]
    assert any("dataset velocity changed since written" in p for p in problems), problems
    assert not any("dataset depth" in p for p in problems)


BAD_PATHS = [
    ("out is the input", ["record-experts", "--worlds", "worlds.h5", "--out", "worlds.h5"], 2, "--out worlds.h5: is also an input"),
    ("out is an input of render", ["render-dataset", "--out", "experts.h5"], 2, "--out experts.h5: is also an input"),
    ("out is a directory", ["record-experts", "--worlds", "worlds.h5", "--out", "adir"], 2, "--out adir: is a directory"),
    ("out under a file", ["record-experts", "--worlds", "worlds.h5", "--out", "worlds.h5/x.h5"], 2, "--out worlds.h5/x.h5: cannot write there"),
    ("png unwritable", ["build-primitives", "--out", "new.h5", "--png", "adir"], 2, "--png adir: is a directory"),
    ("range error names the key", ["record-experts", "--worlds", "worlds.h5", "--out", "new.h5", "--set", "common.limits.v_max=-1"], 2, "common.limits.v_max: must be > 0"),
]


@pytest.mark.parametrize("case, args, code, needle", BAD_PATHS, ids=[b[0] for b in BAD_PATHS])
def test_output_and_range_problems_before_any_work(case, args, code, needle, art, tmp_path, main_in):
    for name in ("worlds.h5", "experts.h5", "primitives.h5"):
        _copy(art, name, tmp_path)
    (tmp_path / "adir").mkdir()
    before = {p: p.stat().st_mtime_ns for p in tmp_path.glob("*.h5")}
    t0 = time.perf_counter()
    proc = main_in(*args, "--preset", "tiny", "-q", cwd=tmp_path)
    elapsed = time.perf_counter() - t0
    assert proc.returncode == code, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], proc.stderr
    assert ".tmp-" not in proc.stderr
    assert {p: p.stat().st_mtime_ns for p in tmp_path.glob("*.h5")} == before  # nothing replaced or written
    assert not list(tmp_path.glob(".*tmp*")) and not list((tmp_path / "adir").iterdir())
    assert elapsed < 20  # refused up front, not after the stage's work


def test_stale_temporaries_of_dead_processes_are_removed(tmp_path):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    stale = tmp_path / f".out.h5.tmp-{dead.pid}"
    live = tmp_path / f".out.h5.tmp-{os.getppid()}"
    other = tmp_path / f".other.h5.tmp-{dead.pid}"
    for p in (stale, live, other):
        p.write_bytes(b"half an artifact")
    assert remove_stale_temporaries(tmp_path / "out.h5") == [stale]
    assert not stale.exists() and live.exists() and other.exists()


# --------------------------------------------------------------------------- signals


def _children(pid: int) -> list[int]:
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.append(int(stat.parent.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state not in ("Z", "X")


def _start_render(art, tmp_path):
    for name in ("worlds.h5", "experts.h5", "primitives.h5"):
        _copy(art, name, tmp_path)
    # large images and one image per shard: slow enough to be caught in the middle
    args = ["render-dataset", "--preset", "tiny", *sum((["--set", s] for s in SMALL), []), "--set", "common.camera.width=640",
            "--set", "common.camera.height=384", "--set", "render_dataset.shard_images=1", "--workers", "2", "-q", "--out", "dataset.h5"]
    proc = subprocess.Popen([*CLI, *args], cwd=tmp_path, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        workers = [c for c in _children(proc.pid) if "spawn_main" in Path(f"/proc/{c}/cmdline").read_bytes().decode(errors="replace")]
        if len(workers) == 2 and list(tmp_path.glob(".dataset.h5.tmp-*")):
            time.sleep(1.0)  # the workers are rendering
            return proc, _children(proc.pid)
        if proc.poll() is not None:
            pytest.fail(f"render-dataset ended before it could be signalled: {proc.stderr.read()}")
        time.sleep(0.2)
    proc.kill()
    pytest.fail("render-dataset never started its two workers")


def _communicate_or_explain(proc, children, timeout):
    """stderr of ``proc`` once it and every holder of its pipes have ended; on a timeout, a failure
    that says who is still alive and where each one waits (then everything is killed)."""
    try:
        return proc.communicate(timeout=timeout)[1]
    except subprocess.TimeoutExpired:
        alive = [p for p in (proc.pid, *children) if _alive(p)]
        where = {p: Path(f"/proc/{p}/wchan").read_text() if Path(f"/proc/{p}/wchan").exists() else "?" for p in alive}
        for p in alive:
            os.kill(p, signal.SIGKILL)
        proc.communicate()
        pytest.fail(f"no exit within {timeout} s: stage {proc.pid} alive={proc.pid in alive}; alive (pid: wchan): {where}")


def _assert_all_gone(pids, within=10.0):
    deadline = time.monotonic() + within
    while time.monotonic() < deadline and any(_alive(p) for p in pids):
        time.sleep(0.2)
    left = [p for p in pids if _alive(p)]
    for p in left:
        os.kill(p, signal.SIGKILL)
    assert not left, f"orphaned: {left}"


@pytest.mark.parametrize("sig, code, word", [(signal.SIGTERM, 143, "terminated"), (signal.SIGINT, 130, "interrupted")],
                         ids=["SIGTERM", "SIGINT"])
def test_signal_stops_the_stage_and_its_workers(sig, code, word, art, tmp_path):
    proc, children = _start_render(art, tmp_path)
    assert len(children) >= 2
    proc.send_signal(sig)
    err = _communicate_or_explain(proc, children, timeout=60)
    assert proc.returncode == code, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"e2eplan: {word}"), err
    _assert_all_gone(children)
    assert not (tmp_path / "dataset.h5").exists() and not list(tmp_path.glob(".dataset.h5.tmp-*"))


def test_sigkill_leaves_no_orphan_and_the_next_run_removes_its_temporary(art, tmp_path, main_in):
    proc, children = _start_render(art, tmp_path)
    proc.kill()
    proc.wait(timeout=30)
    _assert_all_gone(children)
    assert list(tmp_path.glob(".dataset.h5.tmp-*"))  # a killed process cannot clean up ...
    done = main_in("gen-worlds", "--preset", "tiny", "-q", "--out", "dataset.h5", cwd=tmp_path)  # ... the next writer does
    assert done.returncode == 0, done.stderr
    assert not list(tmp_path.glob(".dataset.h5.tmp-*"))


def test_a_signal_while_the_command_line_imports_is_one_line():
    # the console command's entry point: a SIGTERM that lands while e2eplan.cli is still importing
    code = ("import os, signal, sys, time\n"
            "from e2eplan import entry\n"
            "class Interrupted:\n"
            "    def find_spec(self, name, path=None, target=None):\n"
            "        if name == 'e2eplan.cli':\n"
            "            os.kill(os.getpid(), signal.SIGTERM)\n"
            "            time.sleep(5)\n"
            "sys.meta_path.insert(0, Interrupted())\n"
            "sys.argv = ['e2eplan', '--version']\n"
            "entry.main()\n")
    proc = subprocess.run([sys.executable, "-c", code], env=ENV, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 143, proc.stderr
    assert proc.stderr.strip().splitlines() == ["e2eplan: terminated; no artifact was written under the final name"], proc.stderr
    assert proc.stdout == ""
