"""Fixtures of the train tests: a small rendered dataset (3 worlds: train, val, test) per session."""

from __future__ import annotations

import pytest

from tests.support.render_synthetic import train_params


@pytest.fixture(scope="session")
def tiny_data(rendered_data):
    """worlds.h5 (3 worlds of 30 m, one per split), experts.h5 (8 straight rows per world),
    primitives.h5 (k = 3), dataset.h5 (rendered): a copy of the suite's ``rendered_data_dir``."""
    return rendered_data("train_data")


@pytest.fixture(scope="session")
def imitation_model(tiny_data):
    """A model trained 2 epochs in imitation mode on ``tiny_data``."""
    from e2eplan.train.stage import main

    out = tiny_data["dir"] / "model-imitation.h5"
    main(train_params(), tiny_data["dataset"], tiny_data["primitives"], tiny_data["worlds"], "imitation", out, quiet=True)
    return out
