"""The bench's output folder (issue 22, items 4 and 5): an ``--out`` holding an input is refused in
one line before any work, the folder is replaced atomically (an exception, SIGINT or SIGTERM leaves
the old folder intact, or nothing and no empty folders), and a broken network's cubes never count
as safe in the ablation."""

from __future__ import annotations

import copy
import filecmp
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from e2eplan.bench.outdir import atomic_folder, check_out_folder, clean_leftovers
from e2eplan.bench.stage import OUTPUTS
from e2eplan.errors import ConfigError
from tests.bench.bench_cases import BENCH_OVERRIDES, bench_params


def _same_folder(a: Path, b: Path) -> bool:
    names = sorted(p.name for p in a.iterdir())
    return names == sorted(p.name for p in b.iterdir()) and all(filecmp.cmp(a / n, b / n, shallow=False) for n in names)


def _siblings(out: Path) -> list[str]:
    return sorted(p.name for p in out.parent.iterdir() if p.name.startswith(out.name + "."))


def _inputs(d, **change) -> dict:
    names = {"--worlds": "worlds", "--dataset": "dataset", "--primitives": "primitives", "--model": "model", "--baseline": "baseline"}
    return {opt: change.get(key, d[key]) for opt, key in names.items()}


# ------------------------------------------------------------------------- refusals


def test_an_out_holding_an_input_is_refused_before_any_work(bench_data, tmp_path):
    """A model at out/rollouts.h5 (the name of an output): refused by name, the file untouched, and
    the input checks (which read the files) never run."""
    from e2eplan.bench import stage

    out = tmp_path / "bench"
    out.mkdir()
    model = out / "rollouts.h5"
    shutil.copy(bench_data["model"], model)
    before = model.read_bytes()
    called = []
    orig = stage.check_bench_inputs
    stage.check_bench_inputs = lambda *a, **k: called.append(1) or orig(*a, **k)
    try:
        with pytest.raises(ConfigError, match=r"--out .*bench: holds the --model input .*rollouts\.h5"):
            stage.main(bench_params(), bench_data["worlds"], bench_data["dataset"], bench_data["primitives"], model,
                       bench_data["baseline"], out, quiet=True)
    finally:
        stage.check_bench_inputs = orig
    assert not called and model.read_bytes() == before and sorted(os.listdir(out)) == ["rollouts.h5"]
    assert _siblings(out) == []


def test_cli_out_holding_an_input_one_line_exit_2(bench_data, tmp_path):
    out = tmp_path / "bench"
    out.mkdir()
    dataset = out / "predictions.h5"
    shutil.copy(bench_data["dataset"], dataset)
    proc = subprocess.run(_cli_args({**bench_data, "dataset": dataset}, out), capture_output=True, text=True, env=ENV,
                          cwd=tmp_path, timeout=120)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1, proc.stderr
    assert "holds the --dataset input" in lines[0] and "Traceback" not in proc.stderr
    assert filecmp.cmp(dataset, bench_data["dataset"], shallow=False) and sorted(os.listdir(out)) == ["predictions.h5"]


def test_out_folder_checks(bench_data, tmp_path):
    out = tmp_path / "bench"
    assert check_out_folder(out, _inputs(bench_data), OUTPUTS) == out and not out.exists()
    out.mkdir()
    for name in OUTPUTS + (".metrics.json.tmp", ".rollouts.h5.tmp-99999999", ".gitignore"):
        (out / name).write_text("old")
    assert check_out_folder(out, _inputs(bench_data), OUTPUTS) == out  # an earlier bench folder: fine
    (out / "notes.txt").write_text("mine")
    with pytest.raises(ConfigError, match="holds 'notes.txt', which the bench does not write"):
        check_out_folder(out, _inputs(bench_data), OUTPUTS)
    (out / "notes.txt").unlink()
    (out / "sub").mkdir()
    with pytest.raises(ConfigError, match="holds 'sub'"):
        check_out_folder(out, _inputs(bench_data), OUTPUTS)
    with pytest.raises(ConfigError, match="holds the --worlds input"):  # an input anywhere below out
        check_out_folder(bench_data["dir"], _inputs(bench_data), OUTPUTS)
    link = tmp_path / "link"
    link.symlink_to(bench_data["dir"], target_is_directory=True)
    with pytest.raises(ConfigError, match="holds the --worlds input"):  # through a link too
        check_out_folder(link, _inputs(bench_data), OUTPUTS)
    cwd = os.getcwd()
    try:
        os.chdir(out / "sub")
        with pytest.raises(ConfigError, match="contains the working directory"):
            check_out_folder(out, _inputs(bench_data), OUTPUTS)
    finally:
        os.chdir(cwd)


# ------------------------------------------------------------------------- atomic folder


def test_atomic_folder_replaces_only_at_the_end(tmp_path):
    out = tmp_path / "a" / "b" / "bench"
    with pytest.raises(RuntimeError):
        with atomic_folder(out) as tmp:
            (tmp / "metrics.json").write_text("new")
            assert tmp.parent == out.parent and tmp.name == f"bench.tmp-{os.getpid()}"
            raise RuntimeError("boom")
    assert not (tmp_path / "a").exists()  # nothing, and no folder made on the way
    out.parent.mkdir(parents=True)
    out.mkdir()
    (out / "metrics.json").write_text("old")
    for exc in (KeyboardInterrupt, SystemExit):
        with pytest.raises(exc):
            with atomic_folder(out) as tmp:
                (tmp / "metrics.json").write_text("new")
                raise exc()
        assert (out / "metrics.json").read_text() == "old" and _siblings(out) == []
    (out / ".gitignore").write_text("/rollouts.h5\n")  # DVC's, beside its outputs
    with atomic_folder(out) as tmp:
        (tmp / "metrics.json").write_text("new")
        assert (out / "metrics.json").read_text() == "old"  # still the old one while building
    assert (out / "metrics.json").read_text() == "new" and _siblings(out) == []
    assert (out / ".gitignore").read_text() == "/rollouts.h5\n"  # carried over


def test_leftovers_of_a_killed_run_are_cleaned(tmp_path):
    """A process killed between 'old away' and 'new in' leaves <out>.old-<pid> and <out>.tmp-<pid>:
    the next run restores the old folder and removes the temporary one (a live pid's are kept)."""
    out = tmp_path / "bench"
    dead = 2 ** 22 + 12345  # above the default pid_max: no such process
    (tmp_path / f"bench.old-{dead}").mkdir()
    (tmp_path / f"bench.old-{dead}" / "metrics.json").write_text("old")
    (tmp_path / f"bench.tmp-{dead}").mkdir()
    (tmp_path / f"bench.tmp-{os.getppid()}").mkdir()  # a running process's: not ours to touch
    clean_leftovers(out)
    assert (out / "metrics.json").read_text() == "old"
    assert _siblings(out) == [f"bench.tmp-{os.getppid()}"]


def test_an_interrupted_bench_leaves_the_old_folder_intact(bench_data, bench_run, tmp_path, monkeypatch):
    """The closed loop interrupted after the ablation wrote its new predictions.h5: the old folder
    (a copy of the session's bench) is byte for byte what it was, and no temporary folder is left."""
    from e2eplan.bench import stage

    out = tmp_path / "bench"
    shutil.copytree(bench_run, out)

    def interrupted(*args, **kwargs):
        assert (args[5] / "predictions.h5").exists()  # the new ablation is written (in the temporary folder)
        raise KeyboardInterrupt

    monkeypatch.setattr(stage, "run_closed_loop", interrupted)
    d = bench_data
    with pytest.raises(KeyboardInterrupt):
        stage.main(bench_params("bench.max_test_samples=4"), d["worlds"], d["dataset"], d["primitives"], d["model"],
                   d["baseline"], out, quiet=True)
    assert _same_folder(out, bench_run) and _siblings(out) == []


def _cli_args(d, out, extra=()) -> list[str]:
    """``e2eplan bench`` on the bench_data files with the bench tests' settings (and ``extra`` --set)."""
    sets = [a for o in BENCH_OVERRIDES + tuple(extra) for a in ("--set", o)]
    return [sys.executable, "-m", "e2eplan.cli", "bench", "--worlds", str(d["worlds"]), "--dataset", str(d["dataset"]),
            "--primitives", str(d["primitives"]), "--model", str(d["model"]), "--baseline", str(d["baseline"]),
            "--out", str(out), "-q", *sets]


ENV = {**os.environ, "DVC_NO_ANALYTICS": "1", "OMP_NUM_THREADS": "1"}


@pytest.mark.slow
def test_sigterm_during_the_closed_loop_leaves_the_old_folder_intact(bench_data, bench_run, tmp_path):
    out = tmp_path / "bench"
    shutil.copytree(bench_run, out)
    proc = subprocess.Popen(_cli_args(bench_data, out, ("bench.time_limit=30.0",)), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=ENV, cwd=tmp_path)
    tmp = out.with_name(f"bench.tmp-{proc.pid}")
    deadline = time.monotonic() + 120
    while not (tmp / "predictions.h5").exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    assert proc.poll() is None, proc.communicate()[1]
    # The CLI raises Stopped from its signal handler; Python drops an exception raised while a weakref
    # callback or __del__ runs ("Exception ignored in ..."), so the signal is repeated while the run
    # goes on (not sooner: once stopped, the CLI restores the default handler for its last steps).
    while proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=15.0)
        except subprocess.TimeoutExpired:
            pass
    err = proc.stderr.read()
    assert proc.returncode == 128 + signal.SIGTERM, err
    assert err.strip().splitlines()[-1].endswith("no artifact was written under the final name") and "terminated" in err
    assert _same_folder(out, bench_run) and _siblings(out) == []


# ------------------------------------------------------------------------- ablation validity


def test_nan_weights_give_safety_ratio_zero(bench_data):
    """A network whose weights are all NaN (in memory: model files with NaN are refused on reading):
    every test sample's cubes are invalid, so none is safe, whatever the obstacles."""
    import h5py
    import torch

    from e2eplan.bench.ablation import predict, split_test_rows
    from e2eplan.render.dataset_io import read_dataset
    from e2eplan.sim.planners.learned import load_learned
    from e2eplan.train.data import planning_yaw
    from e2eplan.world.io import read_worlds

    d = bench_data
    planner = load_learned(d["model"], top_k=3, optimize=True)[0]
    planner.net = copy.deepcopy(planner.net)  # the loader caches the network
    with torch.no_grad():
        for w in planner.net.parameters():
            w.fill_(float("nan"))
    with h5py.File(d["dataset"]) as f:
        rows = split_test_rows(f["split"][()], 6)
    data = read_dataset(d["dataset"], rows=rows)
    worlds = [r.world for r in read_worlds(d["worlds"])]
    pred = predict(planner, data.depth_m(), data.velocity, data.acceleration, data.goal, worlds, data.world,
                   data.position.astype(np.float64), planning_yaw(data.quaternion), 0.25)
    assert rows.size and not pred.converged.any()
    assert not pred.safe.any()
