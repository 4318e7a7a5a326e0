"""Fixtures of the bench tests: a small rendered dataset (3 worlds: train, val, test), a tiny
imitation and joint model trained on it in seconds, and one benchmark run over them per session."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "render"))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_cases import bench_params  # noqa: E402
from render_synthetic import make_primitives, params, save_experts, straight_experts  # noqa: E402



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
    from e2eplan.render.stage import main as render
    from e2eplan.world.stage import main as gen_worlds

    d = tmp_path_factory.mktemp("bench_data")
    worlds = gen_worlds(params("gen_worlds.count=3", "gen_worlds.width=30", "gen_worlds.length=30",
                               "gen_worlds.val_fraction=0.34", "gen_worlds.test_fraction=0.33"), d / "worlds.h5", quiet=True)
    experts = save_experts(d / "experts.h5", straight_experts(worlds, rows_per_world=8), worlds)
    primitives = make_primitives(experts, d / "primitives.h5", k=3)
    dataset = render(params("build_primitives.k=3"), worlds, experts, primitives, d / "dataset.h5", quiet=True)
    p = bench_params()
    baseline = write_untrained_model(p, primitives, d / "model-imitation.h5", "imitation", seed=0)
    model = write_untrained_model(p, primitives, d / "model.h5", "joint", seed=1)
    return {"dir": d, "worlds": worlds, "experts": experts, "primitives": primitives, "dataset": dataset,
            "baseline": baseline, "model": model}


@pytest.fixture(scope="session")
def bench_run(bench_data):
    """One benchmark over ``bench_data`` (1 worker): the output folder."""
    from e2eplan.bench.stage import main

    d = bench_data
    out = d["dir"] / "bench"
    main(bench_params(), d["worlds"], d["dataset"], d["primitives"], d["model"], d["baseline"], out, quiet=True)
    return out
