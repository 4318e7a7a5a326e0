"""End to end: the tiny preset through every stage by `dvc repro` (which runs the CLI commands of
dvc.yaml); the README test runs the same stages by hand with --preset tiny."""

import contextlib
import io
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tests.support.pictures import colour, dark, read_png

ROOT = Path(__file__).resolve().parent.parent
ENV = {**os.environ, "DVC_NO_ANALYTICS": "1", "MPLBACKEND": "Agg"}


def cli(*args, cwd):
    proc = subprocess.run([sys.executable, "-m", "e2eplan.cli", *args], cwd=cwd, env=ENV, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    return proc


def inspect(path, cwd):
    """``e2eplan inspect PATH --json`` in this process (the same command, without a Python start)."""
    from e2eplan.cli import main

    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert main(["inspect", str(Path(cwd) / path), "--json"]) == 0
    return json.loads(out.getvalue())


TO_TRAIN_JOINT = ("gen_worlds", "record_experts", "build_primitives", "render_dataset", "train_imitation_0", "train_joint_0",
                  "aggregate_1", "train_imitation", "train_joint")
"""The stages `dvc repro train_joint` runs from nothing, in order."""


def ran_stages(out: str) -> set[str]:
    """The stages of TO_TRAIN_JOINT that a `dvc repro` output says it ran."""
    return {stage for stage in TO_TRAIN_JOINT if f"Running stage '{stage}'" in out}


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("dvc") is None, reason="dvc not installed")
def test_dvc_repro_runs_and_reruns_only_what_changed(tmp_path):
    shutil.copy(ROOT / "dvc.yaml", tmp_path / "dvc.yaml")
    shutil.copy(ROOT / ".dvcignore", tmp_path / ".dvcignore")  # as a clone has it: numba caches written by a later stage are no change
    (tmp_path / "e2eplan").symlink_to(ROOT / "e2eplan")
    params = cli("params", "--preset", "tiny", "--yaml", cwd=tmp_path).stdout
    (tmp_path / "params.yaml").write_text(params)

    def dvc(*args):
        proc = subprocess.run(["dvc", *args], cwd=tmp_path, env=ENV, capture_output=True, text=True, timeout=600)
        assert proc.returncode == 0, proc.stdout + proc.stderr
        return proc.stdout

    dvc("init", "--no-scm", "-q")
    # every stage up to training here; the bench stage runs once at the end with a smaller bench
    out = dvc("repro", "train_joint")
    assert ran_stages(out) == set(TO_TRAIN_JOINT)
    # the artifacts dvc wrote (by the CLI commands of dvc.yaml): valid, with provenance chains
    infos = {name: inspect(tmp_path / f"{name}.h5", tmp_path) for name in ("worlds", "experts", "primitives", "dataset", "dataset-agg-1")}
    for name, info in infos.items():
        assert info["valid"], (name, info["problems"])
    experts = infos["experts"]["summary"]
    assert experts["trajectories"] >= 100
    assert set(experts["by_split"]) == {"train", "val", "test"} and experts["by_split"]["test"] > 0
    assert infos["primitives"]["summary"]["k"] == 8
    assert infos["dataset"]["summary"]["samples"] == experts["trajectories"]
    assert experts["perturbed"]["recorded"] > 0  # perturbed starts on the train world
    agg = infos["dataset-agg-1"]
    assert agg["summary"]["samples"] > 0 and agg["summary"]["by_split"] == {"train": agg["summary"]["samples"], "val": 0, "test": 0}
    assert agg["inputs"]["model"]["content_sha256"] == inspect(tmp_path / "model-0.h5", tmp_path)["content_sha256"]
    assert infos["dataset"]["inputs"]["experts"]["content_sha256"] == infos["experts"]["content_sha256"]
    assert infos["primitives"]["inputs"]["experts"]["content_sha256"] == infos["experts"]["content_sha256"]
    assert infos["experts"]["inputs"]["worlds"]["content_sha256"] == infos["worlds"]["content_sha256"]
    models = {name: inspect(tmp_path / f"{name}.h5", tmp_path) for name in ("model-imitation", "model")}
    for name, info in models.items():
        assert info["valid"], (name, info["problems"])
        assert info["inputs"]["dataset"]["content_sha256"] == infos["dataset"]["content_sha256"]
        assert info["inputs"]["dataset_2"]["content_sha256"] == agg["content_sha256"]  # the last round trains on the union
    assert models["model"]["summary"]["mode"] == "joint"
    assert models["model"]["inputs"]["init"]["content_sha256"] == models["model-imitation"]["content_sha256"]
    assert len(models["model-imitation"]["summary"]["history"]) == 2
    assert (tmp_path / "train_imitation" / "plots" / "metrics" / "val" / "top1.tsv").read_text().startswith("step\ttop1\n")
    cli("inspect", "experts.h5", "--png", "experts.png", cwd=tmp_path)
    cli("inspect", "model.h5", "--png", "model.png", cwd=tmp_path)
    pictures = {name: read_png(tmp_path / f"{name}.png") for name in ("primitives", "dataset", "experts", "model")}
    p = pictures["primitives"]  # from above, from the side: the primitives' curves; a colour bar
    assert p.shape[:2] == (550, 1210) and colour(p, (0.13, 0.40, 0.13, 0.9)) > 0.002 and colour(p, (0.46, 0.74, 0.13, 0.9)) > 0.002
    d = pictures["dataset"]  # samples: depth images above, their worlds from above (obstacles, field of view) below
    assert colour(d, (0.04, 0.22, 0.13, 0.38)) > 0.9 and dark(d, (0.04, 0.22, 0.48, 0.93)) > 0.005
    e = pictures["experts"]  # one world from above: obstacles and the coloured expert trajectories
    assert dark(e, (0.15, 0.93, 0.12, 0.9)) > 0.005 and colour(e, (0.15, 0.93, 0.12, 0.9)) > 0.003
    m = pictures["model"]  # the training history, three panels: their curves (one epoch: markers) in the middle
    assert m.shape[1] > 3 * m.shape[0] and all(colour(m, (c - 0.02, c + 0.02, 0.08, 0.85)) > 0 for c in (0.19, 0.52, 0.835))
    assert json.loads((tmp_path / "train_joint" / "metrics.json").read_text())["val"]["samples"] > 0
    assert "Running stage" not in dvc("repro", "train_joint")  # nothing changed: nothing reruns
    # a parameter of the DAgger round: that round and the stages after it run again, none before it
    # (tests/test_registry.py holds every stage's params against the registry; this is the rerun)
    changed = params.replace("aggregate:\n  rounds: 1\n  episodes_per_world: 2\n  seed: 0\n",
                             "aggregate:\n  rounds: 1\n  episodes_per_world: 2\n  seed: 1\n")
    assert changed != params
    (tmp_path / "params.yaml").write_text(changed)
    out = dvc("repro", "train_joint")
    assert ran_stages(out) == {"aggregate_1", "train_imitation", "train_joint"}, out
    assert inspect(tmp_path / "dataset-agg-1.h5", tmp_path)["config"]["aggregate"]["seed"] == 1
    # the bench stage, shortened (one 4 s episode per planner, no speed sweep): only it runs, and
    # `dvc metrics show` prints its metrics
    import yaml

    p = yaml.safe_load(changed)
    p["bench"].update(episodes_per_world=1, speed_limits=[], time_limit=4.0, max_test_samples=16)
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(p, sort_keys=False))
    out = dvc("repro")
    assert "Running stage 'bench'" in out and "Running stage 'train_joint'" not in out
    metrics = json.loads((tmp_path / "bench" / "metrics.json").read_text())
    assert metrics["ablation"]["joint"]["samples"] == 16 and metrics["closed_loop"]["classical"]["episodes"] == 1
    shown = dvc("metrics", "show")
    assert "bench/metrics.json" in shown and "safety_ratio" in shown
    assert "## Table 2" in (tmp_path / "bench" / "report.md").read_text()
