"""The command line against bad models, settings, values and paths (issue 22, points 1, 2, 6, 7, 8):
one line on stderr naming the file or the key, exit 2 for a bad value or path (1 for a bad file),
refused before any work; one writer per output; no empty curves folder after a failure."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import h5py
import numpy as np
import pytest

from tests.test_model_files import SMALL, WEIGHT, _rehash, art  # noqa: F401  (the module's tiny artifacts)

ROOT = Path(__file__).resolve().parent.parent
ENV = {**os.environ, "DVC_NO_ANALYTICS": "1", "MPLBACKEND": "Agg", "PYTHONPATH": str(ROOT)}
BASE = ["--preset", "tiny", *sum((["--set", s] for s in SMALL), [])]
TRAIN = ["train", *BASE, "--set", "train.imitation.epochs=1", "--dataset", "dataset.h5", "--primitives", "primitives.h5",
         "--worlds", "worlds.h5", "-q"]
FLY = ["fly", *BASE, "--worlds", "worlds.h5", "--world", "world_0002", "--set", "sim.time_limit=0.5"]
BENCH = ["bench", *BASE, "--worlds", "worlds.h5", "--dataset", "dataset.h5", "--primitives", "primitives.h5",
         "--model", "model.h5", "--baseline", "model-imitation.h5", "-q"]
FILES = ("worlds.h5", "primitives.h5", "dataset.h5", "model.h5", "model-imitation.h5")


@pytest.fixture
def main_in(monkeypatch, capsys):
    """``e2eplan.cli.main`` in this process: (args, cwd) → returncode, stdout, stderr, seconds."""
    from e2eplan.cli import main

    def run(*args, cwd):
        monkeypatch.chdir(cwd)
        capsys.readouterr()
        t0 = time.perf_counter()
        code = main([*args])
        out = capsys.readouterr()
        return SimpleNamespace(returncode=code, stdout=out.out, stderr=out.err, seconds=time.perf_counter() - t0)

    return run


@pytest.fixture
def work(art, tmp_path):  # noqa: F811
    for n in FILES:
        shutil.copy(art / n, tmp_path / n)
    return tmp_path


def _one_line(proc, code, *needles):
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == code, proc.stderr
    assert len(lines) == 1 and all(n in lines[0] for n in needles), proc.stderr
    assert "Traceback" not in proc.stderr and "--debug for the traceback" not in proc.stderr, proc.stderr
    return lines[0]


def _scale_weight(path, factor=1.01):
    with h5py.File(path, "r+") as f:
        f[WEIGHT][...] = f[WEIGHT][()] * np.float32(factor)


# --------------------------------------------------------------------------- 1, 2: models and settings, up front


@pytest.mark.parametrize("args, bad, out", [
    ([*FLY, "--planner", "learned", "--model", "model.h5", "--out", "o.h5"], "model.h5", "o.h5"),
    ([*TRAIN, "--mode", "joint", "--init", "model-imitation.h5", "--out", "m2.h5"], "model-imitation.h5", "m2.h5"),
    ([*BENCH, "--out", "b"], "model.h5", "b"),
    ([*BENCH, "--out", "b"], "model-imitation.h5", "b"),
], ids=["fly", "train --init", "bench --model", "bench --baseline"])
def test_stages_refuse_a_changed_model_before_any_work(args, bad, out, work, main_in):
    _scale_weight(work / bad)
    proc = main_in(*args, cwd=work)
    _one_line(proc, 1, bad, f"dataset {WEIGHT} changed since written")
    assert not (work / out).exists() and not list(work.glob("*_live")) and proc.seconds < 30


@pytest.mark.parametrize("args, key", [
    ([*FLY, "--planner", "learned", "--model", "model.h5", "--out", "o.h5", "--set", "common.pieces=5"], "common.pieces=5"),
    ([*FLY, "--planner", "learned", "--model", "model.h5", "--out", "o.h5", "--set", "common.camera.hfov_deg=60"], "common.camera.hfov_deg=60"),
    ([*BENCH, "--out", "b", "--set", "common.lam=4"], "common.lam=4"),
], ids=["fly pieces", "fly camera", "bench lam"])
def test_settings_that_contradict_the_model_exit_2_up_front(args, key, work, main_in):
    proc = main_in(*args, cwd=work)
    line = _one_line(proc, 2, key, "model.h5", "it was trained with")
    assert not (work / "o.h5").exists() and not (work / "b").exists() and proc.seconds < 30, line


def test_inspect_json_reports_a_weight_that_is_a_group(work, main_in):
    with h5py.File(work / "model.h5", "r+") as f:
        del f[WEIGHT]
        f.create_group(WEIGHT)
        _rehash(f)
    proc = main_in("inspect", "model.h5", "--json", cwd=work)
    _one_line(proc, 1, "model.h5", f"{WEIGHT} is a group")
    info = json.loads(proc.stdout)
    assert info["valid"] is False and info["problems"] == [f"{WEIGHT} is a group, not a dataset"]


# --------------------------------------------------------------------------- 6: values and paths


BIG = str(2**64)
BAD = [
    ("--device foo", [*TRAIN, "--out", "m.h5", "--device", "foo"], "--device foo: not a torch device"),
    ("fly seed overflow", [*FLY, "--out", "o.h5", "--seed", BIG], "--seed"),
    ("--set train.seed overflow", [*TRAIN, "--out", "m.h5", "--set", f"train.seed={BIG}"], "train.seed: 18446744073709551616 does not fit"),
    ("--scheduler notaurl", ["gen-worlds", *BASE, "--out", "w.h5", "--scheduler", "notaurl"], "'notaurl' is not a Dask scheduler address"),
    ("--scheduler bad port", ["gen-worlds", *BASE, "--out", "w.h5", "--scheduler", "tcp://host:99999"], "--scheduler"),
    ("--live is a file", [*TRAIN, "--out", "m.h5", "--live", "dataset.h5"], "--live dataset.h5: exists and is not a directory"),
    ("--live holds the inputs", [*TRAIN, "--out", "m.h5", "--live", "."], "--live .: holds"),
    ("--live holds other files", [*TRAIN, "--out", "m.h5", "--live", "notes"], "--live notes: holds 'keep.txt'"),
    ("train --out /proc", [*TRAIN, "--out", "/proc/x.h5"], "--out /proc/x.h5: cannot write there"),
    ("fly --out /proc", [*FLY, "--out", "/proc/x.h5"], "--out /proc/x.h5: cannot write there"),
    ("bench --out /proc", [*BENCH, "--out", "/proc/x"], "--out /proc/x: cannot write there"),
    ("fly --world out of range", [*FLY[:-3], "7", *FLY[-2:], "--out", "o.h5"], "--world 7: worlds.h5 has worlds 0..2"),
]


@pytest.mark.parametrize("case, args, needle", BAD, ids=[b[0] for b in BAD])
def test_bad_values_and_paths_exit_2_in_one_line_before_any_work(case, args, needle, work, main_in):
    if "/proc" in " ".join(args) and not Path("/proc/self").exists():
        pytest.skip("no /proc here")
    (work / "notes").mkdir()
    (work / "notes" / "keep.txt").write_text("mine")
    before = {p.name: p.stat().st_mtime_ns for p in work.iterdir()}
    proc = main_in(*args, cwd=work)
    _one_line(proc, 2, needle)
    assert {p.name: p.stat().st_mtime_ns for p in work.iterdir()} == before  # nothing written, replaced or removed
    assert (work / "notes" / "keep.txt").read_text() == "mine" and proc.seconds < 30


def test_device_cuda_without_cuda_exits_2(work, main_in):
    import torch

    if torch.cuda.is_available():
        pytest.skip("this machine has CUDA")
    _one_line(main_in(*TRAIN, "--out", "m.h5", "--device", "cuda", cwd=work), 2, "--device cuda: CUDA is not available")


def test_a_failed_training_run_leaves_no_curves_folder(work, main_in, monkeypatch):
    from e2eplan.train import loop

    def fail(self, *a, **k):
        raise RuntimeError("the first epoch failed")

    monkeypatch.setattr(loop.Trainer, "train_epoch", fail)
    proc = main_in(*TRAIN, "--out", "m.h5", cwd=work)
    assert proc.returncode == 1 and "the first epoch failed" in proc.stderr
    assert not (work / "m_live").exists() and not (work / "m.h5").exists() and not list(work.glob("*.lock"))


def test_train_keeps_its_model_when_the_picture_fails(work, main_in, monkeypatch):
    """The one --png rule (e2eplan.registry.draw_picture) holds for train too: the model is written
    first and stays valid; the failed picture is one line, exit 1, and no PNG."""
    from e2eplan.artifacts import describe_file
    from e2eplan.train import plot

    def fail(*a, **k):
        raise RuntimeError("no canvas")

    monkeypatch.setattr(plot, "save_history_png", fail)
    proc = main_in(*TRAIN, "--out", "m.h5", "--png", "h.png", cwd=work)
    assert _one_line(proc, 1, "wrote m.h5, but not the picture h.png: no canvas")
    assert describe_file(work / "m.h5")["valid"] and not (work / "h.png").exists()


# --------------------------------------------------------------------------- 7: one writer per output


HOLD = "import sys, time\nfrom e2eplan.lock import output_lock\nwith output_lock(sys.argv[1]):\n    print('held', flush=True)\n    time.sleep(120)\n"


def test_a_second_run_on_a_held_output_is_refused_and_its_curves_untouched(work, main_in):
    (work / "m_live" / "plots").mkdir(parents=True)
    (work / "m_live" / "metrics.json").write_text('{"step": 3}\n')
    holder = subprocess.Popen([sys.executable, "-c", HOLD, str(work / "m.h5")], env=ENV, stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        proc = main_in(*TRAIN, "--out", "m.h5", cwd=work)
        _one_line(proc, 2, "--out m.h5", f"pid {holder.pid}", "m.h5.lock")
        assert (work / "m_live" / "metrics.json").read_text() == '{"step": 3}\n' and not (work / "m.h5").exists()
    finally:
        holder.kill()
        holder.wait()


def test_output_lock_is_exclusive_released_and_stale_locks_are_taken_over(tmp_path):
    from e2eplan.errors import BusyError
    from e2eplan.lock import output_lock

    out = tmp_path / "m.h5"
    with output_lock(out) as lock:
        assert lock == tmp_path / "m.h5.lock" and lock.read_text().split() == [str(os.getpid())]
        with pytest.raises(BusyError, match=f"pid {os.getpid()}"):
            with output_lock(out):
                pass
    assert not lock.exists()
    with pytest.raises(KeyError):  # released however the block ends
        with output_lock(out):
            raise KeyError("x")
    assert not lock.exists()
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    lock.write_text(f"{dead.pid}\n")  # left by a process killed outright
    with output_lock(out):
        assert lock.read_text().split() == [str(os.getpid())]
    assert not lock.exists()


def test_a_stale_lock_does_not_stop_training(work, main_in):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    (work / "m.h5.lock").write_text(f"{dead.pid}\n")
    proc = main_in(*TRAIN, "--out", "m.h5", cwd=work)
    assert proc.returncode == 0, proc.stderr
    assert (work / "m.h5").exists() and not list(work.glob("*.lock")) and (work / "m_live" / "metrics.json").exists()


# --------------------------------------------------------------------------- 8: small things


def test_set_reads_1e9_as_a_number(work, main_in):
    from e2eplan.config import load_params, parse_set

    assert parse_set("common.rho=1e3") == (["common", "rho"], 1000.0)
    assert parse_set("a.b=-2.5E-3")[1] == -0.0025 and parse_set('a.b="1e3"')[1] == "1e3"
    assert load_params(preset="tiny", overrides=["common.rho=1e3", "gen_worlds.count=2e0"]).gen_worlds.count == 2
    proc = main_in("params", "--preset", "tiny", "--set", "common.rho=1e3", "--yaml", cwd=work)
    assert proc.returncode == 0 and "rho: 1000.0" in proc.stdout, proc.stderr


def test_fly_takes_quiet_and_a_world_index(work, main_in):
    from e2eplan.world.io import read_worlds

    proc = main_in(*FLY[:-3], "2", *FLY[-2:], "--planner", "classical", "--out", "o.h5", "--quiet", cwd=work)
    assert proc.returncode == 0, proc.stderr
    with h5py.File(work / "o.h5", "r") as f:
        assert f.attrs["world"] == [r.name for r in read_worlds(work / "worlds.h5")][2]


def test_errors_after_the_simulator_loads_are_the_only_line(work):
    """PyBullet prints its build time on stderr when imported; the CLI imports it silenced."""
    _scale_weight(work / "model.h5")
    code = ("import sys\nfrom e2eplan.sim.stage import quiet_pybullet\nquiet_pybullet()\nimport pybullet\n"
            "pybullet.connect(pybullet.DIRECT)\nprint('ok', file=sys.stderr)\n")
    proc = subprocess.run([sys.executable, "-c", code], env=ENV, capture_output=True, text=True, timeout=120)
    assert proc.stderr.strip() == "ok", proc.stderr
    proc = subprocess.run([sys.executable, "-m", "e2eplan.cli", *BENCH, "--out", "b"], cwd=work, env=ENV,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 1 and len(proc.stderr.strip().splitlines()) == 1, proc.stderr


def _rollouts_with_nan_position(art, path):  # noqa: F811
    """A rollouts.h5 (the bench's layout) of one short classical flight, a NaN position rehashed in."""
    from e2eplan.bench.io import Episode, write_rollouts
    from e2eplan.sim.io import read_rollout

    write_rollouts(path, [Episode(rollout=read_rollout(art), speed_limit=4.0, sweep=False)], body_radius=0.15,
                   config={}, inputs={})
    with h5py.File(path, "r+") as f:
        f["episodes/00000/position"][0, 0] = np.nan
        _rehash(f)
    return path


@pytest.fixture(scope="module")
def flight(art, tmp_path_factory):  # noqa: F811
    from e2eplan.cli import main

    d = tmp_path_factory.mktemp("flight")
    cwd = os.getcwd()
    try:
        os.chdir(art)
        assert main([*FLY, "--planner", "classical", "--out", str(d / "flight.h5")]) == 0
    finally:
        os.chdir(cwd)
    return d / "flight.h5"


def test_the_rollout_value_check_covers_each_episode_group(flight, tmp_path):
    from e2eplan.sim.io import rollout_problems

    path = _rollouts_with_nan_position(flight, tmp_path / "rollouts.h5")
    with h5py.File(path, "r") as f:
        assert rollout_problems(f["episodes/00000"], "episodes/00000/") == ["episodes/00000/position has non-finite values"]
        missing = rollout_problems(f["episodes/00000/plans"], "x/")  # not an episode group
    assert missing and all(p.startswith("x/") and p.endswith(" is missing") for p in missing)


def test_inspect_catches_a_nan_position_inside_rollouts_h5(flight, tmp_path):
    import e2eplan.bench.io  # noqa: F401  (registers the schema)
    from e2eplan.artifacts import describe_file

    info = describe_file(_rollouts_with_nan_position(flight, tmp_path / "rollouts.h5"))
    assert info["valid"] is False and "episodes/00000/position has non-finite values" in info["problems"], info["problems"]
