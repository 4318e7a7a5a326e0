"""Fixtures of the aggregate tests: the tiny rendered data (3 worlds of 30 m: train, val, test),
a seeded untrained joint model on its library, and one aggregate round over them."""

from __future__ import annotations

import pytest

from tests.aggregate.agg_cases import agg_params, write_model


@pytest.fixture(scope="session")
def agg_data(rendered_data):
    """A copy of the suite's ``rendered_data_dir`` and model.h5 (a seeded untrained joint model)."""
    d = rendered_data("agg_data")
    p = agg_params()
    model = write_model(p, d["primitives"], d["worlds"], d["dir"] / "model.h5", "joint", seed=1)
    return {**d, "model": model}


@pytest.fixture(scope="session")
def agg_round(agg_data):
    """One round with 1 worker: the dataset path."""
    from e2eplan.aggregate.stage import main

    d = agg_data
    return main(agg_params(), d["worlds"], d["model"], d["primitives"], d["dir"] / "dataset-agg-1.h5", quiet=True)
