"""Fixtures of the bench tests: a small rendered dataset (3 worlds: train, val, test), a tiny
imitation and joint model trained on it in seconds, and one benchmark run over them per session."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "render"))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_cases import bench_params  # noqa: E402
from render_synthetic import tiny_rendered_data  # noqa: E402



def write_untrained_model(p, primitives, out: Path, mode: str, seed: int) -> Path:
    """A model file as ``e2eplan train`` writes it (schema e2eplan/model, the run's ``common``
    config), with a seeded freshly initialised network of the tiny architecture."""
    import torch

    from e2eplan.config import stage_config
    from e2eplan.model.network import PlannerNet
    from e2eplan.primitives.io import read_primitives
    from e2eplan.train.checkpoint import write_model
    from e2eplan.train.stage import build_architecture

    lib = read_primitives(primitives)
    torch.manual_seed(seed)
    net = PlannerNet(build_architecture(p, lib.k, lib.n_points), lib.primitives)
    write_model(out, net, mode=mode, history=[], best_epoch=0, final={}, config=stage_config(p, "common", "train"),
                inputs={"primitives": primitives})
    return out


@pytest.fixture(scope="session")
def bench_data(tmp_path_factory):
    """worlds.h5 (3 worlds of 30 m, one per split), experts, primitives (k = 3), dataset.h5, and
    model-imitation.h5 / model.h5 (seeded untrained networks: the bench tests check the benchmark's
    bookkeeping, not the models; tests/train trains them)."""
    data = tiny_rendered_data(tmp_path_factory.mktemp("bench_data"))
    d, primitives = data["dir"], data["primitives"]
    p = bench_params()
    baseline = write_untrained_model(p, primitives, d / "model-imitation.h5", "imitation", seed=0)
    model = write_untrained_model(p, primitives, d / "model.h5", "joint", seed=1)
    return {**data, "baseline": baseline, "model": model}


@pytest.fixture(scope="session")
def bench_run(bench_data):
    """One benchmark over ``bench_data`` (1 worker): the output folder."""
    from e2eplan.bench.stage import main

    d = bench_data
    out = d["dir"] / "bench"
    main(bench_params(), d["worlds"], d["dataset"], d["primitives"], d["model"], d["baseline"], out, quiet=True)
    return out
