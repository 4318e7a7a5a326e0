"""Fixtures of the bench tests: a small rendered dataset (3 worlds: train, val, test), a tiny
imitation and joint model on it, and one benchmark run over them per session."""

from __future__ import annotations

import pytest

from tests.bench.bench_cases import bench_params
from tests.support.models import write_untrained_model


@pytest.fixture(scope="session")
def bench_data(rendered_data):
    """worlds.h5 (3 worlds of 30 m, one per split), experts, primitives (k = 3), dataset.h5, and
    model-imitation.h5 / model.h5 (seeded untrained networks: the bench tests check the benchmark's
    bookkeeping, not the models; tests/train trains them). A copy of the suite's ``rendered_data_dir``."""
    data = rendered_data("bench_data")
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
