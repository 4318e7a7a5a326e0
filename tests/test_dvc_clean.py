"""Running the code (tests, benchmarks, examples) never makes a DVC stage look changed.

Numba's on-disk cache and Python's bytecode land in ``e2eplan/*/__pycache__``; the stages depend
on those source directories. A DVC project with this repository's ``.dvcignore`` and the real
stages' source dependencies (their commands replaced by a cheap one) must stay clean after the
code paths that compile have run and after new cache files appeared.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parent.parent
ENV = {**os.environ, "DVC_NO_ANALYTICS": "1", "PYTHONPATH": str(ROOT)}
ENV.pop("NUMBA_CACHE_DIR", None)

COMPILE = """
import numpy as np
from e2eplan.geometry import World
from e2eplan.geometry.sdf import signed_distance
from e2eplan.opt import plan_in_cubes
w = World(columns=np.array([[1.0, 1.0, 0.3, 3.0]]), rings=np.zeros((0, 6)), size=np.array([5.0, 5.0, 3.0]))
signed_distance(w, np.array([[0.0, 0.0, 1.0]]))
c = np.stack([np.linspace(0.4, 8.0, 20), np.zeros(20), np.zeros(20)], -1)
assert plan_in_cubes(np.zeros((3, 3)), None, c, np.full(20, 0.5)).converged
"""


def _source_deps() -> list[str]:
    stages = yaml.safe_load((ROOT / "dvc.yaml").read_text())["stages"]
    deps = {d for st in stages.values() for d in st.get("deps", []) if str(d).startswith("e2eplan")}
    return sorted(deps)


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("dvc") is None, reason="dvc not installed")
def test_caches_in_the_source_tree_do_not_change_dvc_status(tmp_path):
    deps = _source_deps()
    assert "e2eplan/opt" in deps and "e2eplan/geometry" in deps
    (tmp_path / "e2eplan").symlink_to(ROOT / "e2eplan")
    shutil.copy(ROOT / ".dvcignore", tmp_path / ".dvcignore")
    (tmp_path / "dvc.yaml").write_text(yaml.safe_dump({"stages": {"code": {"cmd": "echo ran > out.txt", "deps": deps, "outs": ["out.txt"]}}}))

    def dvc(*args):
        proc = subprocess.run(["dvc", *args], cwd=tmp_path, env=ENV, capture_output=True, text=True, timeout=300)
        assert proc.returncode == 0, proc.stdout + proc.stderr
        return proc.stdout

    dvc("init", "--no-scm", "-q")
    assert "Running stage 'code'" in dvc("repro")
    probes = []
    try:
        proc = subprocess.run([sys.executable, "-c", COMPILE], cwd=tmp_path, env=ENV, capture_output=True, text=True, timeout=600)
        assert proc.returncode == 0, proc.stderr
        # new cache files, as a first compile after a code change or a new signature writes them
        for pkg in ("opt", "geometry", "traj", "expert"):
            cache = ROOT / "e2eplan" / pkg / "__pycache__"
            cache.mkdir(exist_ok=True)
            for name in (f"probe_{os.getpid()}.kernel-1.py311.nbi", f"probe_{os.getpid()}.kernel-1.py311.1.nbc",
                         f"probe_{os.getpid()}.cpython-311.pyc"):
                (cache / name).write_bytes(b"cache")
                probes.append(cache / name)
        status = dvc("status")
        assert "changed" not in status and ("up to date" in status or status.strip() == ""), status
        assert "Running stage" not in dvc("repro")
    finally:
        for p in probes:
            p.unlink(missing_ok=True)


@pytest.mark.skipif(shutil.which("git") is None or not (ROOT / ".git").exists(), reason="needs git and a checkout")
def test_dvc_lock_is_not_git_ignored():
    """DVC refuses to write a git-ignored dvc.lock ("'dvc.lock' is git-ignored"), so `dvc repro`
    on a fresh clone would fail at the first stage."""
    proc = subprocess.run(["git", "check-ignore", "-q", "dvc.lock"], cwd=ROOT, capture_output=True)
    assert proc.returncode == 1, "dvc.lock is git-ignored: dvc repro cannot record a run"


def test_dvc_unrolls_the_presets_dagger_rounds():
    """dvc.yaml unrolls aggregate.rounds rounds (every preset the same): aggregate_r flies round
    r − 1's joint model, the last round trains both modes on dataset.h5 and every aggregated set and
    writes the model.h5 / model-imitation.h5 that bench reads; no round reads a later one's file."""
    from e2eplan.config import load_params, preset_names

    stages = yaml.safe_load((ROOT / "dvc.yaml").read_text())["stages"]
    rounds = sorted(int(name.split("_")[1]) for name in stages if name.startswith("aggregate_"))
    assert rounds == list(range(1, len(rounds) + 1))
    for preset in preset_names():
        assert load_params(preset=preset).aggregate.rounds == len(rounds), preset
    R = len(rounds)
    joint_out = {r: ("model.h5" if r == R else f"model-{r}.h5") for r in range(R + 1)}
    agg_sets = [f"dataset-agg-{r}.h5" for r in rounds]
    for r in rounds:
        st = stages[f"aggregate_{r}"]
        assert f"--model {joint_out[r - 1]}" in st["cmd"] and f"--round {r}" in st["cmd"] and f"--out dataset-agg-{r}.h5" in st["cmd"]
        assert joint_out[r - 1] in st["deps"] and st["outs"] == [f"dataset-agg-{r}.h5"] and "aggregate" in st["params"]
    for name, init in (("train_imitation", None), ("train_joint", "model-imitation.h5")):
        cmd, deps = stages[name]["cmd"], stages[name]["deps"]
        assert cmd.count("--dataset ") == 1 + R and all(f"--dataset {d}" in cmd for d in ["dataset.h5", *agg_sets])
        assert all(d in deps for d in ["dataset.h5", *agg_sets]) and (init is None or f"--init {init}" in cmd)
    assert stages["train_joint"]["outs"] == ["model.h5"] and stages["train_imitation"]["outs"] == ["model-imitation.h5"]
    bench = stages["bench"]
    assert "--model model.h5" in bench["cmd"] and "--baseline model-imitation.h5" in bench["cmd"]
    assert {"model.h5", "model-imitation.h5"} <= set(bench["deps"])
